site_name: dajax
site_description: A differentiable JAX simulator of two cooperating robot arms, for tuning their controller gains
docs_dir: docs
strict: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

markdown_extensions:
  - admonition
  - tables
  - attr_list
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            docstring_options:
              # Types live in the signatures, as in optax's docstrings; griffe still warns
              # about a documented parameter that the function does not take.
              warn_missing_types: false
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            heading_level: 3
            members_order: source
            separate_signature: true
            show_signature_annotations: true
            merge_init_into_class: true

# Pieces that pages include (pymdownx.snippets), not pages of their own.
exclude_docs: |
  snippets/

nav:
  - Home: index.md
  - Getting started: getting_started.md
  - Concepts:
      - The model: concepts/model.md
      - The schemes: concepts/schemes.md
      - The cost: concepts/cost.md
      - The tuner: concepts/tuner.md
      - The certificate: concepts/certificate.md
      - The gradient check: concepts/gradient_check.md
      - Arms from a model file: concepts/model_files.md
  - How-to guides:
      - Your own cell file: howto/cell_file.md
      - Your own objective and follower law: howto/own_objective.md
      - Robust tuning: howto/robust.md
      - Sweeps and multi-process jobs: howto/sweeps_jobs.md
      - Reading a run folder: howto/run_folder.md
  - The layout: architecture.md
  - API reference:
      - api/index.md
      - Core: api/core.md
      - Model: api/model.md
      - Simulation: api/simulation.md
      - Tuning: api/tuning.md
  - Verification: verification.md
  - Results: results.md
  - Benchmarks: benchmarks.md
  - Bad input: bad_input.md
  - Development: development.md
  - Background:
      - What dajax simulates: model.md
      - The reference's contract: reference_spec.md
      - Performance log: performance.md
