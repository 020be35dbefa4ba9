site_name: thymio-swarm
site_description: Simulated swarms of Thymio II robots, and controllers for them that learn to communicate.
repo_name: thymio-swarm
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  *.py
theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - search.suggest
    - search.highlight
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      primary: indigo
      toggle: {icon: material/brightness-4, name: Light mode}
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            filters: ["!^_"]
            heading_level: 2
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
      slugify: !!python/object/apply:pymdownx.slugs.slugify {kwds: {case: lower}}
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences
validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Getting started:
      - The PettingZoo env: getting-started.md
      - The vector env: getting-started-vec-env.md
      - A first MAPPO run: getting-started-mappo.md
      - A first imitation run: getting-started-imitation.md
  - Tasks:
      - What the tasks share: tasks.md
      - Distribute: distribute.md
      - Colour: colour.md
      - Spread (2-D): spread.md
      - Majority (2-D): majority.md
      - Hops (2-D): hops.md
      - Controllers: controllers.md
  - Guides:
      - Reinforcement learning: guides/rl.md
      - "RL: the examples in detail": rl.md
      - Imitation learning: imitation.md
      - Reproducing the thesis: reproduction.md
      - The 2-D grid: reproduction-2d.md
      - Running on a cluster: cluster.md
      - Rendering: rendering.md
  - Reference:
      - API:
          - thymio_swarm_env: reference/api-env.md
          - thymio_swarm_env.tasks: reference/api-tasks.md
          - thymio_swarm_env.sim: reference/api-sim.md
          - imitation: reference/api-imitation.md
      - The command line: cli.md
      - The dataset format: dataset.md
      - The robot model: robot-model.md
      - The simulator: simulator.md
      - The vector env: vec_env.md
      - The networks: networks.md
      - The evaluation: evaluation.md
      - The experiment grid: experiment-grid.md
      - What the thesis reports: thesis-results.md
      - Benchmarks: benchmarks.md
  - Results: results.md
  - Changelog: changelog.md
