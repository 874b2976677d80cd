site_name: slamkit
site_description: SLAM filters and factor-graph smoothers on the same data, scored by one evaluator
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Architecture: architecture.md
  - Methods:
      - Overview: methods/index.md
      - EKF-SLAM: methods/ekf.md
      - FastSLAM 1.0 and 2.0: methods/fastslam.md
      - Range-only FastSLAM: methods/ro-fastslam.md
      - UFastSLAM and IUFastSLAM: methods/ufastslam.md
      - Hf SLAM: methods/hfslam.md
      - SAM and iSAM2: methods/smoothers.md
      - HMM topological SLAM: methods/hmm.md
  - Datasets: datasets.md
  - Evaluation: evaluation.md
  - Findings: findings.md
  - References: references.md
  - API: api.md
  - Changelog: changelog.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
  - pymdownx.highlight

extra_javascript:
  - javascripts/mathjax.js
  - https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js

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
            heading_level: 3
            members_order: source
            show_signature_annotations: true
            separate_signature: true
