site_name: accelcal
site_description: Calibrate MEMS accelerometers, and the IMU around them, from still periods.
repo_name: accelcal
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle: {icon: material/brightness-7, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/brightness-4, name: Light mode}
hooks:
  - docs/hooks/cli_reference.py
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
markdown_extensions:
  - admonition
  - tables
  - toc: {permalink: true}
  - pymdownx.superfences
  - pymdownx.details
  - pymdownx.arithmatex: {generic: true}
extra_javascript:
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js
exclude_docs: |
  hooks/
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Guides:
      - Wearables (from GGIR, actipy): guides/wearables.md
      - Drones and robots (from imu_tk, ArduPilot, PX4, kalibr): guides/robotics.md
      - The magnetometer: guides/magnetometer.md
      - Lab and production line: guides/lab.md
  - Concepts:
      - The model and its gauge: concepts/model.md
      - Still periods: concepts/still.md
      - Uncertainty and refusals: concepts/uncertainty.md
      - Units and export conventions: concepts/conventions.md
  - Benchmarks: benchmarks.md
  - Reference:
      - Command line: reference/cli.md
      - Python API: reference/python.md
  - Development: development.md
