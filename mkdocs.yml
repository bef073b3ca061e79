# The documentation site: `make docs` builds it into site/ with --strict (a broken link or
# reference fails the build), and tests/test_docs.py runs the same build.
site_name: soaprl
site_description: Teach robots with corrective feedback (COACH) while learning what the teacher wants (SOAP).
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  font: false            # no web fonts fetched by the pages
  features:
    - content.code.copy
    - navigation.sections

nav:
  - Home: index.md
  - Quickstart: quickstart.md
  - Teach it yourself: keyboard.md
  - Teach from a browser (studies): studies.md
  - Your own environment:
      - own-environment.md
      - Task files: tasks.md
  - Reproducing the paper:
      - reproducing.md
      - Cart-pole report: results/cartpole/report.md
      - Cart-pole claims, 0.1.0 to now: results/cartpole/claims-table.md
      - Cart-pole, fixed-budget REIRL: results/cartpole-reirl-fixed/report.md
      - Cart-pole, 20 teachers (issue 26): results/cartpole-teachers/report.md
      - Visual-servo report: results/visual-servo/report.md
      - Claims, measures, fair baselines: claims.md
  - Running on a cluster: cluster.md
  - RL engines: rl.md
  - Robustness study: robustness.md
  - Learned rewards: objectives.md
  - Visual servoing: visual_servo.md
  - File formats: formats.md
  - Minari datasets: minari.md
  - API reference: api.md
  - Troubleshooting: troubleshooting.md

# The reproductions' raw files.
exclude_docs: |
  results/*/teaching/
  results/reirl-eps/
  results/plateau/
  results/robustness/*.md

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
  - pymdownx.highlight
  - pymdownx.arithmatex

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_root_heading: true
            show_root_full_path: false
            show_source: false
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            filters: ["!^_"]
