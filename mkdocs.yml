site_name: idmpc
site_description: Application-oriented optimal input design and fast MPC of nonlinear systems
repo_url: ""
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Input design:
      - The method in plain words: method.md
      - The mathematics: theory.md
      - The scenario file: scenario-format.md
      - Built-in scenarios:
          - Results: scenarios/README.md
          - fir-p-stationary: scenarios/fir-p-stationary.md
          - fir-p-closedloop: scenarios/fir-p-closedloop.md
          - fir-mpc-unconstrained: scenarios/fir-mpc-unconstrained.md
          - fir-mpc-constrained: scenarios/fir-mpc-constrained.md
          - arx-mpc: scenarios/arx-mpc.md
          - dcmotor-mpc: scenarios/dcmotor-mpc.md
          - pendulum-balance-id: scenarios/pendulum-balance-id.md
          - arm-track-id: scenarios/arm-track-id.md
          - quadtank-nmp-mpc: scenarios/quadtank-nmp-mpc.md
          - mpcx-linear: scenarios/mpcx-linear.md
          - mpcx-nonlinear: scenarios/mpcx-nonlinear.md
      - From design to a real experiment: experiment.md
  - Several inputs and outputs: mimo.md
  - Fast MPC:
      - Guide: mpc.md
      - The benchmark plants: plants.md
      - A plant from a rig's data: rig.md
      - The MPC on a target (C): deploy.md
  - Studies at scale: scaling.md
  - Architecture: architecture.md
  - API reference: api.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_signature_annotations: false
            members_order: source
            heading_level: 3
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
validation:
  links:
    # pages link to files beside the docs (examples/, the README); tests/test_docs.py checks
    # every relative link of the README and the docs against the repository instead
    not_found: info
    absolute_links: info
    unrecognized_links: info
