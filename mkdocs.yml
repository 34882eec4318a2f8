site_name: cpgjax
docs_dir: docs
site_dir: site
strict: true
nav:
  - Home: index.md
  - User guide: guide.md
  - Design notes: design.md
  - API reference: api.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
