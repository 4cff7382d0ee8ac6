# The manual: `mkdocs build --strict` (CI) or `mkdocs serve`. Built-in theme only: nothing is fetched.
site_name: fiberslice
site_description: CAM for continuous-fiber material extrusion
docs_dir: docs
site_dir: site
theme:
  name: mkdocs
  highlightjs: false   # the built-in theme would load highlight.js from a CDN when the pages are viewed
  navigation_depth: 3
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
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
  - Using fiberslice:
      - Commands: commands.md
      - Input files: formats.md
      - Process parameters: process-parameters.md
      - G-code conventions: gcode.md
      - Toolpath report: viewer.md
      - Several machines: distributed.md
  - Method: method.md
  - Stages:
      - Medial axis: stages/medial-axis.md
      - Seeding: stages/seeding.md
      - Fitting: stages/fitting.md
      - Spans: stages/spans.md
      - Ordering: stages/ordering.md
      - Joining and the cut ledger: stages/joining.md
      - Alternation: stages/alternation.md
      - Walls, floors, roofs and fiber regions: stages/regions.md
      - Gap fill: stages/gap-fill.md
      - Metrics: stages/metrics.md
      - Baselines: stages/baselines.md
  - Fixtures: fixtures.md
  - The continuity bound: continuity-bound.md
  - Performance: performance.md
  - Measured:
      - Overview: measured/index.md
      - Comparison: measured/compare.md
      - Continuity: measured/continuity.md
      - Alternation study: measured/study-alternation.md
      - Alignment budget: measured/study-budget.md
      - Cut cost: measured/study-cut-cost.md
      - Budget per configuration: measured/study-budget-configs.md
      - Seeding: measured/seeding.md
      - Fitting: measured/fitting.md
      - Ordering: measured/ordering.md
      - Metrics: measured/metrics.md
      - Plan speed: measured/plan.md
      - Plan profile: measured/plan-profile.md
      - Plan speed per slice: measured/plan-tall.md
      - G-code: measured/gcode.md
      - Bézier: measured/bezier.md
      - Medial axis: measured/medial-axis.md
  - Design decisions: design-decisions.md
  - Architecture: architecture.md
