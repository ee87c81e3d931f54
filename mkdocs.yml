site_name: matsm
site_description: Multi-agent model-based RL with multi-step generative models (Temporal Segment Models) in JAX
docs_dir: docs
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
nav:
  - Home: index.md
  - What holds: results.md
  - Guide:
      - Command line: guide/cli.md
      - Environments: guide/environments.md
      - Add your environment: add_your_environment.md
      - Data: guide/data.md
      - Models and training: guide/models.md
      - Planning: guide/planning.md
      - What a run folder promises: guide/reliability.md
      - Speed: guide/speed.md
  - Experiments:
      - Table 1 and Figure 3: experiments/table1.md
      - Box bumper, Figures 5 and 6: experiments/box_bumper.md
      - MADDPG: experiments/maddpg.md
      - Tables 2-4 and Figure 4: experiments/two_robot.md
      - Simple spread and simple tag: experiments/evaluate.md
      - Where the multi-step model wins: experiments/gap.md
  - API:
      - Environments: api/envs.md
      - Data: api/data.md
      - Models: api/models.md
      - Planning: api/planning.md
      - Baselines: api/baselines.md
      - Experiments: api/experiments.md
      - Run folders and configs: api/runs.md
  - Benchmarks: benchmarks.md
  - Changelog: changelog.md
validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  not_found: warn
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            # types come from the signatures; a duck-typed parameter (a JAX env, a config) needs none.
            # A documented parameter that the signature lacks still fails the build.
            # A Returns section is one value, in prose (a colon in it is not a type's).
            docstring_options:
              warn_missing_types: false
              returns_multiple_items: false
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
