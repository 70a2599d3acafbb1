# The documentation book: `mkdocs build --strict` (tests/test_docs.py runs it) fails on a broken
# link or anchor, a page missing from the nav, or a nav entry without a page.
site_name: Drive-file development suite
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  not_found: warn
nav:
  - Home: index.md
  - User guide:
      - Set-up: guide/setup.md
      - Running a campaign: guide/campaigns.md
      - Targets and drives: guide/files.md
      - Target preparation and drive sets: driveset.md
      - Sign-off: guide/signoff.md
      - Long campaigns: guide/long-campaigns.md
      - Several rigs and two machines: guide/rigs.md
      - The campaign record: campaign_record.md
      - Parameter reference: parameters.md
      - Python API: python-api.md
  - The rig-bridge contract: rig-bridge.md
  - Method:
      - The method: method.md
      - Numerical choices: numerics.md
      - Benchmarks: benchmarks.md
  - Rigs:
      - The emulated rigs: rigs.md
      - The rig models: rig_model.md
      - The default target: default_target.md
  - Development:
      - Architecture: architecture.md
      - The test suite: tests.md
