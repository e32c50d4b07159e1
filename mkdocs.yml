site_name: Eely OSF suite
site_description: An open ROS 2 suite for robust operational-space controllers of the Eely underwater snake robot
docs_dir: docs
site_dir: build/site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts:
      - The vehicle model: concepts/model.md
      - The control stack: concepts/control.md
      - The imperfect world: concepts/world.md
  - Scenarios: scenarios.md
  - The node suite: nodes.md
  - Writing a plugin: plugins.md
  - Campaigns: campaigns.md
  - Seeing a run: visualisation.md
  - The real-driver contract: driver.md
  - Benchmarks: benchmarks.md
  - Architecture: architecture.md
  - Reference:
      - Scenario keys: reference/scenario.md
      - Nodes, topics and parameters: reference/nodes.md
      - Command line: reference/cli.md
  - API:
      - Laws: api/laws.md
      - Tasks: api/tasks.md
      - Model: api/model.md
      - Scenario: api/scenario.md
      - Controller: api/controller.md
      - Runner: api/runner.md
  - Changelog: changelog.md
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - pymdownx.highlight
  - pymdownx.arithmatex:
      generic: true
extra_javascript:
  - https://unpkg.com/mathjax@3/es5/tex-mml-chtml.js
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
