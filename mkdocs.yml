site_name: topotorch
site_description: Topology-informed trajectory prediction with homotopy classes, in PyTorch
docs_dir: docs
# `mkdocs build --strict` (run by .ci/run) turns every warning into a failure: a broken
# link or anchor, a missing snippet, an API object that does not resolve.
strict: true
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

# docs/tables/ holds the Markdown tables that commands write; pages include them
# (pymdownx.snippets, `--8<--`) and they are not pages of their own.
exclude_docs: |
  tables/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Your own recordings: recordings.md
  - Evaluation: evaluation.md
  - Results:
      - Toy data: results/toy.md
      - Grand Central: results/grand-central.md
      - "Grand Central: the details": gc_results.md
      - Where topology pays: results/topology.md
      - "The conditional MDN": results/mdn.md
      - Learning curves: learning_curve.md
      - Experts told the class: experts.md
      - ETH/UCY: eth_ucy.md
  - Sweeps and search: sweeps.md
  - Online prediction: online.md
  - Errors and recovery: errors.md
  - Library tour: library.md
  - Benchmarks: benchmarks.md
  - Contributing:
      - Adding a high level: contributing/highlevel.md
      - Adding an expert: contributing/expert.md
      - Adding a dataset: contributing/dataset.md
  - API reference:
      - api/index.md
      - topotorch: api/topotorch.md
      - topotorch.topology: api/topology.md
      - topotorch.data: api/data.md
      - topotorch.distributions: api/distributions.md
      - topotorch.highlevel: api/highlevel.md
      - topotorch.lowlevel: api/lowlevel.md
      - topotorch.selection: api/selection.md
      - topotorch.evaluation: api/evaluation.md

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [docs]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            heading_level: 2
