site_name: tiltquad-px4
site_description: Model, PX4 mixer/airframe generator, HIL/SITL bridge and flight-log tools for tilt-rotor multicopters on PX4
docs_dir: docs
strict: true
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/unit_brackets.py
  - docs/hooks/results_tables.py
  - docs/hooks/sphinx_roles.py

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

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            show_submodules: true
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 1
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_if_no_docstring: false

nav:
  - Home: index.md
  - User guide:
      - Vehicle model: guide/model.md
      - Mixers and airframes: guide/mixer.md
      - Controllers and estimators: guide/control.md
      - Simulator and demo: guide/sim.md
      - Campaigns: guide/campaign.md
      - PX4 SITL: guide/sitl.md
      - Companion: guide/companion.md
      - Companion and PX4: guide/companion-px4.md
      - Flight logs: guide/log.md
      - Identification: guide/identify.md
      - Python API: guide/python.md
  - File formats:
      - Vehicle TOML: formats/vehicle.md
      - Scenario TOML: formats/scenario.md
      - Campaign TOML: formats/campaign.md
      - metrics.json: formats/metrics.md
      - Recording channels: formats/recording.md
      - Motion-capture stream: formats/mocap.md
  - Architecture: architecture.md
  - Validation: validation.md
  - Performance: performance.md
  - API reference:
      - tiltquad_px4.model: api/model.md
      - tiltquad_px4.gnc: api/gnc.md
      - tiltquad_px4.sim: api/sim.md
      - tiltquad_px4.px4: api/px4.md
      - tiltquad_px4.recording: api/recording.md
      - tiltquad_px4.logs: api/logs.md
      - sitl_bridge: api/sitl_bridge.md
