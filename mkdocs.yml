site_name: omnilpv
site_description: Certified switching quasi-LPV tracking control of a four-wheeled omnidirectional robot
docs_dir: docs
site_dir: build/site
strict: true
exclude_docs: |
  gen_cli.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

hooks:
  - docs/gen_cli.py

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.superfences

extra_javascript:
  - javascripts/mathjax.js
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            docstring_options:
              warn_missing_types: false
            docstring_section_style: table
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_submodules: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: true
            heading_level: 2

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Tutorials:
      - The paper's robot: tutorials/paper-robot.md
      - Your own robot, from a log to C code: tutorials/own-robot.md
      - Campaigns: tutorials/campaigns.md
      - Fault tolerance: tutorials/fault-tolerance.md
  - Guides:
      - Experiments as files: guides/experiments.md
      - Saturation-aware and robust designs: guides/saturation-robust.md
      - C code and MCAP logs: guides/export.md
      - The estimator in C: guides/c-estimator.md
      - The HTML report: guides/report.md
      - MuJoCo, identification, validation: guides/mujoco.md
      - The LPV toolbox: guides/lpv-toolbox.md
      - Tests that fail when the code is wrong: guides/testing.md
      - Performance: guides/performance.md
      - Sensors: guides/sensors.md
      - On a ROS 2 robot: guides/ros2.md
  - Theory:
      - The model and its corrections: theory/model.md
      - The LMIs: theory/lmis.md
      - Lyapunov conditions of the LPV layer: theory/lyapunov.md
      - What each certificate proves: theory/certificates.md
      - The sampled-data closed loop: theory/closed-loop.md
      - Fault tolerance, the equations: theory/fault-tolerance.md
      - The MuJoCo robot and identification: theory/identification.md
      - Any wheel layout: theory/wheel-layouts.md
      - State from encoders and a gyro: theory/estimation.md
      - Timing and the power stage: theory/timing.md
  - Reference:
      - Command line: cli.md
      - Package layout: layout.md
      - API:
          - omnilpv: api/omnilpv.md
          - omnilpv.lpv: api/lpv.md
          - omnilpv.robot: api/robot.md
          - omnilpv.control: api/control.md
          - omnilpv.estimation: api/estimation.md
          - omnilpv.sim: api/sim.md
          - omnilpv.plants: api/plants.md
          - omnilpv.fault: api/fault.md
          - omnilpv.studies: api/studies.md
          - omnilpv.export: api/export.md
          - omnilpv.report: api/report.md
          - omnilpv.ros2: api/ros2.md
