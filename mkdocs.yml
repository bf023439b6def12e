site_name: plugnav
site_description: Plug-and-play vision-and-language navigation in continuous environments with a frozen VLM
repo_name: plugnav
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            show_source: false
            members_order: source
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Commands: commands.md
  - Configuration:
      - How configuration works: configuration-guide.md
      - Every key: configuration.md
  - Agents and strategies:
      - The agent and its strategies: strategies.md
      - The graph strategy: strategy-graph.md
  - Evaluation:
      - Metrics, sweeps, comparisons: evaluation.md
      - Unimodal ablations: ablations.md
  - When things fail: failures.md
  - The embedded simulator: simulator.md
  - Habitat and Matterport3D: habitat.md
  - Scaling out:
      - Ray and SLURM: scaling.md
      - Serving with vLLM: vllm.md
  - Fine-tuning: fine-tuning.md
  - Benchmark:
      - plugnav bench: benchmark.md
      - The GPU check: gpu-check.md
  - Testing: testing.md
  - Architecture: architecture.md
  - API:
      - plugnav.core: api/core.md
      - plugnav.testing: api/testing.md
      - plugnav.tables: api/tables.md
  - Results:
      - Overview: results/index.md
      - The demo: results/demo.md
      - Waypoints oracle: results/waypoints-oracle.md
      - Strategies: results/strategies.md
      - The graph strategy: results/graph.md
      - vLLM: results/vllm.md
      - The GPU check: results/gpu.md
      - Throughput: results/throughput.md
      - Profiling: results/profiling.md
      - Paired comparisons and sweeps: results/evaluation.md
      - Learning checks: results/learning-checks.md
      - Ablations and the learning check with power: results/ablations.md
      - Mutation scores: results/mutation.md
      - Test suite and CI: results/ci.md
