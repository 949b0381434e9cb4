site_name: robosperm_jax
site_description: A differentiable JAX simulator of the magnetically actuated soft robotic sperm
docs_dir: docs
site_dir: site
strict: true
# The fragments in generated/ are included into the pages (pymdownx.snippets), not pages of
# their own; the generator scripts are not part of the site.
exclude_docs: |
  /generated/*.md
  /generate.py
  /scripts/
  __pycache__/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - toc.follow
  palette:
    - scheme: default
      primary: indigo
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      primary: indigo
      toggle:
        icon: material/brightness-4
        name: Light mode

# Every link to a page or an anchor must resolve: mkdocs --strict turns these into errors.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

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
  - pymdownx.snippets:
      # Paths are relative to the repository root (where mkdocs runs): docs/generated/...,
      # examples/... A missing file is an error, not an empty include.
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            extensions:
              - docs/scripts/griffe_lists.py
            docstring_style: null
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_bases: false
            members_order: source
            filters: ["!^_"]
            heading_level: 3
            show_signature_annotations: false
            separate_signature: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Examples: examples.md
  - Guide:
      - Robot, fluid and fields: guide-fields.md
      - The two tail models: guide-tail-models.md
      - Tethered robots: guide-tethered.md
      - Speeds from a prescribed stroke: guide-stroke.md
      - Statuses and failures: guide-status.md
      - Sweeps, sharding, multi-host: guide-sweeps.md
      - Design and calibration: guide-design.md
      - Command line: guide-cli.md
  - Model and numerics: model.md
  - Architecture: architecture.md
  - Validation: validation.md
  - Performance: performance.md
  - Findings: findings.md
  - API reference: api.md
