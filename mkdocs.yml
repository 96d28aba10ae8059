# The documentation site: `make docs` (warnings are errors; CI builds it through the tests)
site_name: coopctrl
site_description: Decentralized cooperative manipulation with implicit communication, on Pinocchio
docs_dir: docs
site_dir: build/site
strict: true
theme:
  name: readthedocs
  navigation_depth: 2
exclude_docs: |
  *.py
  *.sh
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - tables
  - toc:
      permalink: true
nav:
  - Home: index.md
  - Installing: install.md
  - Simulate it, step by step: getting-started.md
  - Command line: command-line.md
  - Your own robots: own-robots.md
  - Design a team: design-a-team.md
  - The paper's 1-D comparison: paper-1d.md
  - Two youBots in 3-D: youbots-3d.md
  - Recordings: recordings.md
  - Any simulator: simulators.md
  - One process per robot: processes.md
  - Teams of N: teams.md
  - Friction: friction.md
  - Robustness: robustness.md
  - Notebooks:
      - notebooks.md
      - notebooks/01_prescribed_performance_1d.md
      - notebooks/02_youbot_task_space.md
      - notebooks/03_two_youbots_meshcat.md
      - notebooks/04_load_sharing.md
      - notebooks/05_design_a_team.md
      - notebooks/06_your_own_robots.md
  - Examples: examples.md
  - Departures from the paper: departures.md
  - Speed: speed.md
  - API: api.md
  - Design document: design.md
