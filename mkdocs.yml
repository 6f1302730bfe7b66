# make docs (and make test): mkdocs build --strict, so a broken link or a page left out is an error
site_name: sdins
site_description: SDINS initial axes erection on a swaying pad
docs_dir: docs
site_dir: build/site
theme:
  name: mkdocs
nav:
  - Home: index.md
  - Using a real IMU: feeds.md
  - The live link: live-link.md
  - SocketCAN and vcan0: vcan.md
  - The adaptive filter: adaptive.md
  - Campaigns: campaigns.md
  - Reading the results: outputs.md
  - Watch it: watch.md
  - Python: python.md
  - Architecture: architecture.md
  - The model: model.md
  - Performance: performance.md
  - Authenticated control: security.md
  - Command line: cli.md
  - Fault matrix: fault_matrix.md
  - Soak: soak.md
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
markdown_extensions:
  - tables
  - toc:
      permalink: true
