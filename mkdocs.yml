site_name: ballplate
site_description: Perception, calibration, control and firmware for a ball-balancing 3-RPS Stewart platform
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: false
            show_root_toc_entry: false
            heading_level: 3
            members_order: source
            filters: ["!^_"]

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Guides:
      - First day: guides/first-day.md
      - Balance the ball: guides/balancing.md
      - Bring a rig up: guides/bring-up.md
      - Calibrate the camera: guides/calibration.md
      - Identify the rig: guides/identify.md
      - Track the ball: guides/tracking.md
      - Firmware and the live rig: guides/firmware.md
      - Run the simulator: guides/simulator.md
      - Bounce, catch and sequences: guides/bounce.md
      - Write and tune a controller: guides/tuning.md
      - Run sweeps on many machines: guides/sweeps.md
      - Run the tests: guides/testing.md
  - Reference:
      - Commands and flags: reference/commands.md
      - Rig config: reference/config.md
      - Metrics: reference/metrics.md
      - Exit codes: reference/exit-codes.md
      - Rerun entities: reference/rerun.md
      - Python API: reference/api.md
      - Architecture: reference/architecture.md
      - Kinematics: reference/kinematics.md
      - Controllers and estimator: reference/controllers.md
      - Robust design: reference/robust-design.md
      - Identification fit: reference/identify.md
      - Tracker and sources: reference/tracker.md
      - Pixy2: reference/pixy2.md
      - Datasets: reference/datasets.md
      - Calibration file: reference/calibration-file.md
      - Firmware: reference/firmware.md
      - Protocol: reference/protocol.md
      - Plant model: reference/plant-model.md
      - Bounce feasibility: reference/bounce-feasibility.md
      - Gymnasium environment: reference/gym.md
  - Benchmarks:
      - Control: benchmarks/control.md
      - Bounce: benchmarks/bounce.md
      - Robustness: benchmarks/robustness.md
      - Identify: benchmarks/identify.md
      - Fidelity to the paper: benchmarks/fidelity.md
      - Simulator: benchmarks/simulator.md
      - Perception: benchmarks/vision.md
      - Pixy2 feed: benchmarks/pixy2.md
      - Calibration: benchmarks/calibration.md
      - Firmware link: benchmarks/link.md
      - Mutation testing: benchmarks/mutation.md
  - Changelog: changelog.md
