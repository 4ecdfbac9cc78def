# The documentation site: `pip install -e ".[docs]"`, then `mkdocs serve` (live) or
# `mkdocs build --strict` (into out/site/). Scenario pages, the committed card and the MathJax
# files are generated at build time by tools/docs_site (see its hooks.py).
site_name: swarm_marl
site_description: >-
  A multi-agent RL benchmark for robot swarms built on the algorithms of A. Priolo's PhD thesis
  "Swarming Algorithms for Multi-Robot Systems".
docs_dir: docs
site_dir: out/site        # git-ignored, like every build output under out/
strict: true

theme:
  name: material
  font: false            # system fonts: the site loads nothing from the network
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: indigo
      toggle:
        icon: material/weather-night
        name: Dark mode
    - scheme: slate
      primary: indigo
      toggle:
        icon: material/weather-sunny
        name: Light mode

# the hooks also add tools/docs_site/markdown_ext.py's GitHubLike extension (two-space list
# indents, no underscore emphasis) to the extensions below
hooks:
  - tools/docs_site/hooks.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              # our docstrings type their arguments in the signature and name pairs together
              # ("pos, vel: ..."): neither is a documentation error
              warn_missing_types: false
              warn_unknown_params: false
            extensions:
              - tools/docs_site/griffe_rst.py
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            filters: ["!^_"]
            heading_level: 2

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

extra_javascript:
  - javascripts/mathjax.js
  - assets/mathjax/tex-svg-full.js

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Using the environments:
      - The API: usage.md
      - Faults and noise: faults.md
      - Unicycle dynamics: unicycle.md
  - Scenarios: []   # every registered scenario, filled by tools/docs_site/hooks.py
  - Baselines and theorems: baselines.md
  - Training:
      - Stable-Baselines3: training/sb3.md
      - TorchRL: training/torchrl.md
      - BenchMARL: training/benchmarl.md
      - RLlib: rllib.md
      - JAX (jax_env, train.jax_ppo): jax.md
  - Results:
      - Evaluating and comparing: evaluation.md
      - Learned vs analytic: results.md
      - Robustness: robustness.md
      - How tasks are scored: scoring.md
  - Benchmark card:
      - The card: card.md
      - The committed card: card/committed.md
      - Tuning the learners: tuning.md
  - Benchmarks: benchmarks.md
  - Theory: theory.md
  - API reference:
      - swarm_marl: api/swarm_marl.md
      - Environments: api/envs.md
      - Scenarios: api/scenarios.md
      - Core kernels: api/core.md
      - Baselines: api/baselines.md
      - Rendering: api/render.md
  - Adding a scenario: adding-a-scenario.md
  - Development: development.md
  - Changelog: changelog.md
