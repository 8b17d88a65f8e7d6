# The documentation site: docs/ with the Material theme and an API reference generated from the
# docstrings (mkdocstrings). Serve it with `mkdocs serve`, build it with `mkdocs build --strict`
# (CI does: a broken link or a missing reference fails it); needs the `docs` extra.
site_name: SmoothGym
site_description: Gymnasium environments, smoothness wrappers and metrics, the LipsNet actor and reference agents for smooth control with reinforcement learning.
docs_dir: docs
site_dir: site
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            # Args: / Examples: sections are Google style; "a, b: ..." lines name several
            # parameters at once, which Google style does not know: no warning for them.
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 3
            members_order: source
            filters: ["!^_"]
            show_signature_annotations: true
            separate_signature: true

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

# docs/make_env_figures.py draws the env figures; it is not a page.
exclude_docs: |
  *.py
  *.npz

nav:
  - Home: index.md
  - Environments:
      - Double integrator: envs/double_integrator.md
      - Vehicle tracking: envs/vehicle_tracking.md
      - Vehicle sine: envs/vehicle_sine.md
      - Vehicle double lane change: envs/vehicle_double_line.md
      - Dynamics: dynamics.md
  - Wrappers, metrics, setups:
      - Wrappers: wrappers.md
      - Smoothness metrics: metrics.md
      - Paper setups: setups.md
  - LipsNet: lipsnet.md
  - Agents:
      - Python API: python-api.md
      - Reference TD3: td3.md
      - SAC and PPO: sac-ppo.md
      - Smoothing methods: methods.md
      - Model-based agents: model_based.md
      - Exporting a policy: export.md
      - Model zoo: zoo.md
      - Sweeps and reports: sweeps.md
      - Populations: populations.md
      - Reliability: reliability.md
      - Stable-Baselines3: sb3.md
  - Results:
      - Learning sanity: results-learning-sanity.md
      - Actor comparison: results-actors.md
      - Paper section 4.1: results-paper-4.1.md
      - Paper section 4.2: results-paper-4.2.md
      - Paper section 4.3: results-paper-4.3.md
      - Paper section 4.4: results-paper-4.4.md
      - SAC and PPO: results-sac-ppo.md
  - Benchmarks: benchmarks.md
  - API reference:
      - smoothgym: api/smoothgym.md
      - lipsnet: api/lipsnet.md
      - agents: api/agents.md
