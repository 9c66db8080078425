"""swarmdrl: designing controllers of robot swarms with deep reinforcement learning."""

__version__ = "0.1.0"
