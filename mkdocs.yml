site_name: swarmdrl
site_description: >-
  Designing controllers of robot swarms with deep reinforcement learning: a reproduction
  of the doctoral thesis "Optimizing Controllers of Swarm Robotic Systems with Deep
  Reinforcement Learning" by Xiaotong Nie.
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - content.code.copy
    - search.highlight

markdown_extensions:
  - attr_list
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn

nav:
  - Home: index.md
  - The batched protocol: protocol.md
  - Environments: environments.md
  - Training and run folders: training.md
  - Curricula and STACL: curricula.md
  - Merge and the Safety Check: merge.md
  - Round trip: roundtrip.md
  - DQN and explanations: dqn.md
  - Other trainers (SB3, RLlib, TorchRL, BenchMARL): trainers.md
  - Reproducing the thesis: reproduce.md
  - Architecture: architecture.md
  - Results:
      - results/index.md
      - Chapter 3, wall jump: results/chapter3.md
      - Chapter 4, merge: results/chapter4.md
      - Chapter 5, round trip: results/chapter5.md
  - Benchmarks: benchmarks.md
  - Cluster: cluster.md
