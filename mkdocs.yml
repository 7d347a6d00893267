# The reference in docs/, built by `make docs` (mkdocs build --strict) into out/site/.
site_name: Fencing Avatar
site_description: Generalized cognitive maps for a fencing limb (the brain) and the robot that embodies it (the Avatar).
docs_dir: docs
site_dir: out/site
theme:
  name: mkdocs
strict: true
validation:  # broken links and anchors fail the strict build
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
# One page per part. A new page: add a line to its group. A page in docs/ but not here is
# still built and reachable by its links; mkdocs lists it at INFO level ("exist in the docs
# directory, but are not included in the nav").
nav:
  - Home: index.md
  - The contract:
      - The limb and the settings: limb-and-settings.md
  - The Avatar:
      - API: avatar-api.md
      - OpenAPI: openapi.md
      - The live page: live-page.md
      - Robot mode: robot-mode.md
      - Wiring the Dynamixel arm: dynamixel.md
      - Wheeled base: wheeled-base.md
      - The controller: controller.md
      - Read traffic and the stream: load.md
      - Compose: compose.md
  - The brain:
      - Hand-space: handspace.md
      - Occupancy: occupancy.md
      - Generalized cognitive maps: gcm.md
      - The two solvers: solvers.md
      - The paper's figures: figures.md
      - Strategies and semantics: strategies.md
      - The planning pipeline: planning.md
      - Live fencing: live-fencing.md
      - Deciding within 250 ms (anytime): anytime.md
      - Semantic memory: memory.md
  - Quality:
      - Reliability: reliability.md
      - Threat model: threat-model.md
      - Benchmarks: benchmarks.md
      - REST and telemetry speed: rest-speed.md
      - Tests: tests.md
