site_name: gmrules
site_description: Deformable bodies simulated by rules on generalized maps
docs_dir: docs
strict: true
# under strict, each of these is an error
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections

# the reference pages are generated from the code before every build
hooks:
  - docs/gen_reference.py

exclude_docs: |
  gen_reference.py
  figures/*.log
  tutorial/out/

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: [docs]
      check_paths: true

nav:
  - Home: index.md
  - Tutorial: tutorial.md
  - Design: design.md
  - Reference:
      - Language: reference/language.md
      - Standard library: reference/std.md
      - Command line: reference/cli.md
  - How-to:
      - ParaView: howto/paraview.md
      - Sweeps: howto/sweeps.md
      - Benches and stability maps: bench.md
      - Jerboa files: jerboa.md
      - Stiffness of the std springs: stiffness.md
