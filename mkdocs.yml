site_name: robopursuit
site_description: Pursuit–evasion robots under uncertainty — pymunk physics, Bayesian tracking, Q-learning of behaviors
docs_dir: docs
site_dir: site
strict: true
# Drafts are the other engineers' pages waiting to be folded in (docs/drafts/README.md).
exclude_docs: |
  hooks/
  drafts/
hooks:
  - docs/hooks/schema.py
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/hooks/griffe_rst_tables.py:RstSimpleTables
            docstring_style: google
            docstring_options:
              # The code's docstrings document several parameters on one line (`x, y: ...`)
              # and rely on the signatures' annotations for types.
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            show_if_no_docstring: false
            filters: ["!^_"]
            heading_level: 2
            merge_init_into_class: true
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
  - Manual:
      - Commands: commands.md
      - Worlds: worlds.md
      - Generated mazes: mazes.md
      - Python and your own code: python.md
      - Estimation: estimation.md
      - Learning and experiments: learning.md
      - gymnasium and PettingZoo: envs.md
      - Batched worlds: batch.md
      - Training with deep-RL libraries: training.md
      - Recording and viewing: recording.md
      - Reliability: reliability.md
  - Measurements:
      - Results: results.md
      - Benchmarks: benchmarks.md
      - Changelog: changelog.md
  - Design:
      - Design: design.md
      - Library notes: library-notes.md
  - API reference:
      - Simulation: api/simulation.md
      - World: api/world.md
      - Estimation: api/estimation.md
      - Learning: api/learning.md
      - Envs: api/envs.md
      - Recording: api/recording.md
      - Experiments: api/experiments.md
      - Registry and contract: api/registry.md
