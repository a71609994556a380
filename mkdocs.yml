# The coavoid documentation site: `make docs` builds it into site/ (tests/test_docs_site.py
# builds it with --strict on every test run, so that the docs cannot rot).
site_name: coavoid
site_description: >-
  Closed-form cooperative collision avoidance for several robot arms (Zhang, Ma, Zong,
  Stipanovic 2026), with a Lyapunov certificate at run time
docs_dir: docs
strict: true

theme:
  name: material
  font: false          # no web fonts: the site works offline
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy

hooks:
  - tools/docs_hooks.py   # generates the commands and benchmark tables at build time
  - tools/docs_tables.py  # keeps the numbers of the report tables on one line

extra_css:
  - stylesheets/extra.css # wide tables scroll; numbers do not wrap

# Large generated data stay in the repository, out of the site.
exclude_docs: |
  *.parquet
  *.csv
  .lock

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - attr_list
  - admonition
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_signature_annotations: false
            separate_signature: true

nav:
  - Home: index.md
  - Quick start: quickstart.md
  - The math: math.md
  - Scenario format: scenarios.md
  - Files and formats: formats.md
  - Architecture: architecture.md
  - URDF arms: urdf.md
  - Commands: commands.md
  - Animations: animate.md
  - API reference:
      - reference/index.md
      - Library guide: api.md
      - Package: reference/package.md
      - Arms and geometry: reference/model.md
      - Cell and State: reference/cell.md
      - Controllers: reference/control.md
      - Simulation: reference/sim.md
      - Metrics: reference/metrics.md
      - Scenarios: reference/scenarios.md
      - Campaigns: reference/campaign.md
      - MuJoCo plant: reference/plant.md
      - Output: reference/output.md
      - Studies: reference/studies.md
  - Results:
      - Run reports: report.md
      - Paper reproduction: reproduction/report.md
      - Comparison: comparison.md
      - Comparison tables: comparison/comparison.md
      - Deadlocks: deadlocks/report.md
      - Real arms in 3-D: spatial.md
      - MuJoCo plant: mujoco.md
      - Robustness: robustness/robustness.md
      - Bounded-torque threshold: robustness/bounded/bounded.md
      - Bounded-torque randomized swaps: robustness/bounded-campaign/campaign.md
      - Campaigns: campaigns.md
      - Demo campaign: campaigns/demo/summary.md
      - Campaign swaps-10k: campaigns/swaps-10k/summary.md
      - Campaign swaps-10k-default: campaigns/swaps-10k-default/summary.md
      - Campaign pandas-1k: campaigns/pandas-1k/summary.md
      - Campaign ur5s-1k: campaigns/ur5s-1k/summary.md
      - Campaign three-arms-1k: campaigns/three-arms-1k/summary.md
      - Gain sweep: campaigns/gain-sweep/summary.md
  - Baselines:
      - CBF-QP: baselines.md
      - MPC: mpc.md
  - Performance:
      - Compiled core: batch.md
      - Benchmark results: benchmarks.md
