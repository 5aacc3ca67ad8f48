site_name: pendjax
site_description: A JAX workbench for differentiable tuning of pendulum controllers
docs_dir: docs
# Default output under build/ (git-ignored); .ci/checks builds into a temporary folder instead.
site_dir: build/site
# The griffe extension under docs/api is tooling, not a page.
exclude_docs: |
  *.py
# Build: mkdocs build --strict (part of .ci/checks); read locally: mkdocs serve

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          # The package is read from the source tree (static analysis; nothing is imported).
          paths: [.]
          options:
            # pendjax's own dataclass decorators (pytree_dataclass, plant_dataclass) give classes their
            # __init__; the docstrings' Sphinx roles (:func:`place`) become cross-references.
            extensions:
              - docs/api/_griffe_pytree_dataclasses.py:PytreeDataclasses
              - docs/api/_griffe_pytree_dataclasses.py:SphinxRoles
            docstring_style: numpy
            docstring_section_style: table
            show_source: false
            show_root_heading: false
            show_symbol_type_heading: true
            show_signature_annotations: true
            separate_signature: true
            signature_crossrefs: false
            merge_init_into_class: true
            members_order: source
            filters: ["!^_"]
            show_submodules: false
            heading_level: 2

nav:
  - Home: index.md
  - Design: design.md
  - Benchmarks: benchmarks.md
  - Past one machine: distributed.md
  - API reference:
      - pendjax: api/pendjax.md
      - plants: api/plants.md
      - actuators: api/actuators.md
      - signals: api/signals.md
      - linear: api/linear.md
      - design: api/design.md
      - controllers: api/controllers.md
      - sim: api/sim.md
      - metrics: api/metrics.md
      - tune: api/tune.md
      - robust: api/robust.md
      - distributed: api/distributed.md
      - fastmath: api/fastmath.md
      - storage: api/storage.md
      - plots: api/plots.md
      - animation: api/animation.md
      - compilation_cache: api/compilation_cache.md
      - compiles: api/compiles.md
      - validation: api/validation.md
