site_name: grainpipe
site_description: Exact event-driven simulation of gravity-driven granular flow in narrow pipes
docs_dir: docs
site_dir: site
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Tutorials:
      - A first simulation: tutorials/01_first_simulation.py
      - Density waves: tutorials/02_density_waves.py
      - A sweep over the plane: tutorials/03_sweep.py
      - Recordings: tutorials/04_recordings.py
      - "A closed pipe: sedimentation": tutorials/05_closed_pipe.py
      - "The slow corner falls freely": tutorials/06_free_fall.py
      - "The atlas from Python": tutorials/07_atlas.py
  - Guides:
      - The engine: engine.md
      - Physics beyond the paper: physics.md
      - Measurement and steady state: measurement.md
      - Density waves: waves.md
      - Reproducing the paper: reproduce.md
      - The atlas: atlas.md
      - Sweeps and clusters: sweeps.md
      - Guarantees: guarantees.md
      - Performance: performance.md
      - Contributing: contributing.md
  - API reference: api.md
plugins:
  - search
  - mkdocs-jupyter:
      execute: true
      allow_errors: false
      include: ["tutorials/*.py"]
      include_source: true
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            members_order: source
            show_root_heading: true
            inherited_members: true
            heading_level: 2
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
