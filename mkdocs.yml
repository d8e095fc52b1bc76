site_name: crowdmap
site_description: Crowd-flow mapping, localization and planning for robots in dense crowds
docs_dir: docs
strict: true
nav:
  - Home: index.md
  - API reference:
      - Tracks and observations: api/observations.md
      - Flow maps and the mapper: api/mapping.md
      - Localization: api/localization.md
      - Planning: api/planning.md
      - Metrics: api/metrics.md
      - Datasets and interchange: api/datasets.md
      - Simulation: api/sim.md
      - Experiments: api/experiments.md
      - Gymnasium environment: api/gym.md
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [python]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
