# The qlearn documentation site. `python3 dev.py docs` builds it into site/ with --strict (a warning
# fails the build); `python3 dev.py docs --serve` serves it. Every ```python and ```console block
# marked exec="on" runs while the site is built (markdown-exec), so a failing block fails the build.
site_name: qlearn
site_description: Q-learning that is fast and honest, and the book Hands-On Q-Learning with Python redone with it.
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  _support/

theme:
  name: material
  font: false            # no Google Fonts: the site works offline and loads nothing from outside
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.highlight

hooks:
  - docs/_support/hooks.py

plugins:
  - search
  - markdown-exec
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            # Many parameters are typed in prose ("[B, n_actions] float32"), not annotations, and
            # some docstrings document two parameters on one line ("low, high: ..."); neither is
            # an error in the docs, so griffe is not asked to warn about them.
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 3
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences

nav:
  - Home: index.md
  - Tutorials:
      - tutorials/index.md
      - "1-2 · States, rewards and value iteration": tutorials/concepts.md
      - "3 · The env API in Gymnasium": tutorials/gym-api.md
      - "3 · The random baseline on Taxi": tutorials/random-baseline.md
      - "4 · Q-learning on Taxi, SARSA on the cliff": tutorials/q-learning.md
      - "5 · A network in NumPy, by hand": tutorials/numpy-network.md
      - "5 · The Q-network": tutorials/q-network.md
      - "6 · DQN on CartPole": tutorials/dqn.md
      - "7 · Bandits: which ad to show": tutorials/bandits.md
      - "8 · More environments, A/B versus bandit": tutorials/more-envs.md
      - "8 · Your own environment": tutorials/own-env.md
      - "8 · Continuous control: TD3 and SAC": tutorials/continuous-control.md
      - "Reproduce the book's numbers": tutorials/reproduce.md
  - How-to guides:
      - how-to/index.md
      - Tune hyperparameters: how-to/tune.md
      - Compare agents soundly: how-to/compare.md
      - Write a report: how-to/report.md
      - Track with TensorBoard or MLflow: how-to/track.md
      - Bring your own network: how-to/own-network.md
      - Train on any Gymnasium env: how-to/gymnasium-env.md
      - Write a native JAX env: how-to/native-env.md
      - Resume an interrupted run: how-to/resume.md
      - Watch an agent, make a GIF: how-to/watch.md
      - Serve a bandit live: how-to/serve.md
      - Run qlearn serve in production: how-to/serve-production.md
  - Explanations:
      - explanations/index.md
      - One compiled program: explanations/one-program.md
      - Caches, memory limits, damaged files: explanations/caches-and-limits.md
      - Exact optimum, best within the limit: explanations/optimum.md
      - The run folder: explanations/run-folder.md
      - "TD3: a learned maximiser": explanations/td3.md
      - "SAC: the squashed Gaussian": explanations/sac.md
      - "PQN: no replay, no target network": explanations/pqn.md
      - "Distributional DQN: C51 and QR-DQN": explanations/distributional.md
  - Reference:
      - reference/index.md
      - CLI: reference/cli.md
      - API: reference/api.md
      - HTTP API of qlearn serve: reference/http-api.md
