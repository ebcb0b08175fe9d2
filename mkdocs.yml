# The documentation site: `mkdocs serve` to read it locally, `mkdocs build --strict` in .ci/run
# (a broken link, anchor or API reference fails the build). Needs `pip install -e ".[docs]"`.
site_name: susie_bench
site_description: >-
  The SuSIE paper (Black et al., ICLR 2024) as a benchmark you can pip install: headless MuJoCo
  re-creations of CALVIN and of the paper's WidowX scenes, agents, evaluation and tables.
docs_dir: docs
strict: true

# The render scripts live in docs/ for now; they are code, not pages.
exclude_docs: |
  __pycache__/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: Light mode

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences:
      custom_fences:
        - name: mermaid
          class: mermaid
          format: !!python/name:pymdownx.superfences.fence_code_format
  # docs/leaderboard.md includes leaderboard/README.md, the one copy of the entries' notes.
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            # Types live in the signatures, and "Args:" entries sometimes group parameters
            # ("options, **settings"): neither is an error in a docstring, so neither fails the build.
            docstring_options:
              warn_missing_types: false
              warn_unknown_params: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            merge_init_into_class: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Environments:
      - CALVIN envs: calvin-envs.md
      - WidowX scenes: widowx-scenes.md
  - Tasks and protocols: tasks-and-protocols.md
  - Running evaluations: evaluation.md
  - Agents: agents.md
  - Training each model: training.md
  - Data:
      - Collection and formats: data.md
      - LeRobot datasets: lerobot.md
  - Serving and your own policy: bring_your_own_policy.md
  - Benchmarks and measured numbers: benchmarks.md
  - Leaderboard: leaderboard.md
  - Reproducibility notes: reproducibility.md
  - Architecture: architecture.md
  - API reference:
      - api/index.md
      - Environments: api/envs.md
      - Tasks: api/tasks.md
      - Agents: api/agents.md
      - Evaluation: api/evaluation.md
      - Data: api/data.md
      - Experts and collection: api/experts.md
      - Serving and wire format: api/serving.md
      - Tables: api/tables.md
