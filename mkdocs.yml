# The documentation site: `mkdocs serve` (then http://127.0.0.1:8000) or `mkdocs build` (into site/).
# tests/test_docs.py builds it with --strict, so a broken link or a missing page fails the suite.
site_name: curiosity
site_description: PPO driven by forward-dynamics curiosity, with the whole large-scale study built in
docs_dir: docs
site_dir: site
theme:
  name: material
  features: [navigation.sections, content.code.copy]
hooks:
  - docs/hooks.py    # the run-schema tables, generated from curiosity/schema.py
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
validation:
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - How the code reads: code.md
  - Experiments:
      - Running: running.md
      - Study grids: study-grids.md
      - Environments beyond Atari: environments.md
  - Clusters:
      - Clusters: clusters.md
      - One run on many processes: distributed.md
  - Analysis: analysis.md
  - Operations: operations.md
  - What a run records: schema.md
  - Performance:
      - Performance: performance.md
      - Measurements, session by session: measurements.md
  - Tests: tests.md
  - The authors' code: authors-code.md
