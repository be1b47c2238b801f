site_name: ptnet
site_description: Physically feasible vehicle trajectory prediction (PTNet and its baselines)
repo_name: ptnet
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_submodules: true
            show_source: false
            members_order: source
            heading_level: 2
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Datasets:
      - Datasets: datasets.md
      - The embedded town: town.md
      - Goal paths and labels: samples.md
  - Models: models.md
  - Metrics: metrics.md
  - Leaderboards and submissions: leaderboards.md
  - Sweeps and reports: sweeps.md
  - Performance: performance.md
  - Reliability and scale-out: reliability.md
  - Design: design.md
  - Results history:
      - 2026-12-24: history/2026-12-24.md
  - API reference:
      - reference/index.md
      - ptnet.metrics: reference/metrics.md
      - ptnet.contracts: reference/contracts.md
      - ptnet.data: reference/data.md
      - ptnet.models: reference/models.md
      - ptnet.losses: reference/losses.md
      - Training and checkpoints: reference/training.md
      - ptnet.tools: reference/tools.md
      - ptnet.tasks: reference/tasks.md
