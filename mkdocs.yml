# The documentation site: `make docs` builds it into site/ with warnings as errors (mkdocs build --strict).
site_name: swingup
site_description: Two-degree-of-freedom swing-up control of underactuated systems, from the model to the rig
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  font: false  # system fonts: the site loads nothing from the network
  palette:
    primary: indigo
    accent: indigo

extra_css:
  - stylesheets/extra.css

hooks:
  - tools/docs_hooks.py

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite

plugins:
  - search
  - mkdocs-jupyter:
      include: ["*.ipynb"]
      execute: !ENV [SWINGUP_DOCS_EXECUTE, true]  # SWINGUP_DOCS_EXECUTE=false: a quick look at the pages, not a build to publish
      allow_errors: false
      include_source: true
      kernel_name: python3
      ignore_h1_titles: true
      cache: false  # executed on every build, so that the pages show what this version computes
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            members_order: source
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]

nav:
  - Home: index.md
  - The method: method.md
  - Tutorials:
      - The paper's case: tutorials/01_paper_case.ipynb
      - Your own plant: tutorials/02_own_plant.ipynb
      - Tuning the weights: tutorials/03_tuning.ipynb
      - The apparatus and Monte Carlo: tutorials/04_apparatus.ipynb
      - Export to C and FMUs: tutorials/05_export.ipynb
      - The rig in real time: tutorials/06_rig.ipynb
  - Command line: cli.md
  - Guides:
      - Architecture: architecture.md
      - The reference, multi-start and minimum time: trajectory.md
      - A reference shaped for robustness: robust_reference.md
      - The apparatus: apparatus.md
      - The rig protocol: protocol.md
  - API reference:
      - reference/index.md
      - Models: reference/models.md
      - Trajectory: reference/trajectory.md
      - LQR: reference/lqr.md
      - Control: reference/control.md
      - Simulation: reference/simulation.md
      - Pipeline: reference/pipeline.md
      - Tuning and analysis: reference/tuning.md
      - Files (io): reference/io.md
      - Figures and reports: reference/viz.md
      - Rig: reference/rig.md
      - Code generation: reference/codegen.md
      - python-control: reference/interop.md
      - Errors: reference/errors.md
