# The documentation site: `mkdocs serve` to read it while editing, `mkdocs build --strict` (run
# by .ci/run) to check it: a broken link, a missing page or a missing included file fails.
# Needs the `docs` extra: pip install -e '.[docs]'.
site_name: racecar
site_description: Wall following and a safety gate for a 1/10-scale car, without ROS
copyright: MIT licence, the racecar authors

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

# The reference pages are generated at build time from the code (docs/reference.py).
hooks:
  - docs/reference.py

# Scripts, and the measured fragments the results pages include, are not pages of their own.
exclude_docs: |
  *.py
  /results/measured/

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

nav:
  - Home: index.md
  - Using it:
      - Installing on the car: car.md
      - Calibration: calibration.md
      - Configuration: configuration.md
      - Command line: cli.md
      - Simulator and maps: simulator.md
      - Safety: safety.md
      - Keep going: keep-going.md
      - Write your own controller: controller.md
      - Sweeps and tuning: sweeps.md
      - Run logs and the live view: logs.md
  - Design:
      - Protocols and their sources: design/protocols.md
      - The steering law: design/steering.md
      - Choices, and what was tried: design/choices.md
  - Results:
      - Tables I to III: results/tables.md
      - Settling: results/settling.md
      - Sweeps and tuning: results/sweeps.md
      - Race tracks: results/tracks.md
      - Faults and calibration: results/faults.md
      - Benchmarks: results/benchmarks.md
  - Development: development.md
  - Changelog: changelog.md
