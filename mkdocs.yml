# The docs site: `mkdocs serve` (http://127.0.0.1:8000) or `mkdocs build --strict` (site/); needs no network.
# Pages: docs/*.md as they are, plus the API reference (docs/api/, rendered from the docstrings by mkdocstrings).
site_name: ulrzoo
site_description: Privacy-preserving semantic segmentation from ultra-low-resolution (16x16) RGB
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  font: false        # no web fonts: the site works offline
  features:
    - navigation.sections
    - content.code.copy

nav:
  - Home: index.md
  - Architecture: ARCHITECTURE.md
  - Backbones: BACKBONES.md
  - Fidelity to the paper: FIDELITY.md
  - Navigation: NAV.md
  - Performance: PERFORMANCE.md
  - Privacy: PRIVACY.md
  - Sweeps: SWEEPS.md
  - API reference:
      - models: api/models.md
      - data: api/data.md
      - metrics: api/metrics.md
      - inference: api/inference.md
      - privacy: api/privacy.md
      - nav: api/nav.md
      - deploy: api/deploy.md

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            docstring_options:
              # the code's docstrings group parameters ("a, b: ...") and leave types to the annotations
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            show_signature_annotations: true
            separate_signature: true

validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: info
    unrecognized_links: warn
