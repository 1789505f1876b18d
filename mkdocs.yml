site_name: neupro-gym
site_description: Semantic safety costs for simulated manipulation
docs_dir: docs
exclude_docs: |
  hooks/
site_dir: build/site
use_directory_urls: false  # the built site also reads from file:// (build/site/index.html)
strict: true
validation:
  anchors: warn  # with strict, a link to a missing heading fails the build
extra_css:
  - stylesheets/extra.css
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Install: install.md
  - Guides:
      - Wrap a robosuite env: guides/wrapper.md
      - Write and lint rules: guides/rules.md
      - The perception model and training: guides/perception.md
      - Scenes, oracles and the dataset: guides/dataset.md
      - Agents and logging: guides/agents.md
      - The shield and calibrated thresholds: guides/shield.md
      - Benchmarks and results: guides/benchmarks.md
      - Run on a Ray cluster: guides/ray.md
  - API reference:
      - Wrappers and the shield: api/wrappers.md
      - Agents: api/agents.md
      - Rules and reasoning: api/logic.md
      - Perception: api/perception.md
      - Datasets, training, evaluation, calibration: api/training.md
      - Ray: api/distributed.md
      - Scenes and tasks: api/envs.md
      - Pictures: api/visualize.md
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]  # envs/ and agents/ install as neupro_gym.envs, neupro_gym.agents
          options:
            extensions:
              - docs/hooks/docstrings.py:MarkdownDocstrings
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            show_root_full_path: false
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
