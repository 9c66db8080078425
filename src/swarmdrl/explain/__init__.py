"""Explanations of camera-driven policies (thesis ch. 5): deconvnet reconstructions,
Grad-CAM heatmaps and occlusion tests. They work on any torch CNN policy: a module
mapping an image batch ``[B, C, H, W]`` to Q-values or logits ``[B, A]``."""
