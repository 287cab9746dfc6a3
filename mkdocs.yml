site_name: flexlab
site_description: Dashboard, real-time loop and offline tools for a flexible-link manipulator lab
docs_dir: docs
site_dir: build/docs
strict: false  # `make test` builds with --strict: a broken link or a stale reference fails
exclude_docs: |
  hooks/
theme:
  name: material
  font: false  # no web fonts: the site is built and read offline
  features:
    - navigation.sections
    - content.code.copy
plugins:
  - search
  - offline
hooks:
  - docs/hooks/reference.py
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.details
nav:
  - Home: index.md
  - Operator's guide:
      - The dashboard: operator/dashboard.md
      - Identification and design: operator/identification.md
      - Commissioning a payload: operator/commissioning.md
  - Scripting guide: scripting.md
  - Command line guide: cli-guide.md
  - Theory:
      - The plant model: theory/model.md
      - Controllers and design: theory/controllers.md
      - Identification: theory/identification.md
      - Commissioning and the twin: theory/commissioning.md
  - How it works:
      - The real-time worker: internals/worker.md
      - The DAQ boundary: internals/daq.md
      - The web application: internals/web.md
      - Storage: internals/storage.md
      - Layout of the code: internals/layout.md
  - Figures:
      - Benchmarks: figures/benchmarks.md
      - Reliability: figures/reliability.md
  - Reference:
      - Command line: reference/cli.md
      - HTTP API (OpenAPI): reference/api.md
      - REST and websocket: reference/rest.md
