# A ready GitHub Actions workflow: gate a repository on its arm design and keep the report.
#
# Copy this file to .github/workflows/design-gate.yml in the repository that holds your design (my_arm.toml),
# and set SMC_VERIFY below to where this toolkit is installed from (a released package name, a wheel URL or a
# `git+` URL of its repository, pinned to a tag or commit so the gate is reproducible).
#
# The gate is `python -m verify.bounds my_arm.toml --check`: exit 0 certified; exit 1 not certified or
# undecided, with the one-line reason printed; exit 2 bad spec (one line naming the field). A change that loses
# certification fails the job. The report (HTML and PDF) is made and uploaded whatever the verdict, so a failed
# gate comes with the witness that broke it.
name: design-gate

on:
  push:
  pull_request:

env:
  SPEC: my_arm.toml
  SMC_VERIFY: smc-verify  # e.g. "git+https://<host>/<owner>/smc-verify@v0.1.0"

jobs:
  certify:
    runs-on: ubuntu-24.04
    timeout-minutes: 30
    steps:
      - uses: actions/checkout@v4

      - uses: actions/setup-python@v5
        with:
          python-version: "3.12"
          cache: pip

      - name: Install the toolkit
        run: python -m pip install "$SMC_VERIFY"

      - name: Gate - the design must be certified
        run: python -m verify.bounds "$SPEC" --check --out build/cert

      - name: Report (also when the gate failed)
        if: always() && hashFiles('build/cert/certificate.json') != ''
        run: python -m reports "$SPEC" --out build/report --cert build/cert/certificate.json

      - name: Upload the report
        if: always() && hashFiles('build/report/report.html') != ''
        uses: actions/upload-artifact@v4
        with:
          name: design-report
          path: |
            build/report/report.html
            build/report/report.pdf
            build/report/sim/metrics.json
            build/cert/certificate.json
          if-no-files-found: error
          retention-days: 30
