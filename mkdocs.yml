# The documentation site: `mkdocs serve` (live, http://127.0.0.1:8000) or
# `mkdocs build --strict` (what CI runs; writes site/, git-ignored).
# Needs the docs extra: pip install ".[docs]" (the test extra includes it).
site_name: wbqp
site_description: >-
  Prioritized kinematic control of redundant dual-arm/hand robots: extended-finger contact
  kinematics, strict QP hierarchies (ProxSuite) and the augmented-projection law.
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  _ext/
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - The planar exchange: case-study.md
  - Your own robot: own-robot.md
  - The math as implemented: math.md
  - Formats:
      - Scenario files: scenarios.md
      - Run records: record.md
  - Command line: cli.md
  - Viewing a run: viewer.md
  - Faults and stress campaigns: faults.md
  - Benchmark method: benchmarks.md
  - The compiled core: compiled-core.md
  - API reference:
      - wbqp: api/index.md
      - wbqp.model: api/model.md
      - wbqp.tasks: api/tasks.md
      - wbqp.constraints: api/constraints.md
      - wbqp.hierarchy: api/hierarchy.md
      - wbqp.control: api/control.md
      - wbqp.plants: api/plants.md
      - Scenarios, simulation, records: api/run.md
      - IK without an object: api/ik.md
      - Errors: api/errors.md
      - Figures, summary, viewer: api/output.md
      - wbqp.bench: api/bench.md

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: indigo

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [.]
      check_paths: true
  - pymdownx.details

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            extensions:
              - docs/_ext/rest_markup.py:RestMarkup
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            show_if_no_docstring: true
            heading_level: 2
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: true
            filters: public
