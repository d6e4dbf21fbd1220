site_name: cosup-toolkit
site_description: Single-shot ultrahigh-speed imaging (COSUP) - a physical bench simulator, lab calibration and reconstruction
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Concepts:
      - Architecture and units: architecture.md
      - The optics: optics.md
      - The render: render.md
      - The sensor: sensor.md
      - Reconstruction: reconstruction.md
  - How-to:
      - From lab files to a video: lab.md
      - Sensitivity studies: studies.md
      - Studies on a Ray cluster: ray.md
  - Benchmarks: benchmarks.md
  - API reference:
      - physics (the operator contract): api/physics.md
      - reconstruct: api/reconstruct.md
      - scenes: api/scenes.md
      - optics_sim: api/optics_sim.md
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            show_signature_annotations: true
            separate_signature: true
validation:
  links:
    not_found: warn
    anchors: warn
