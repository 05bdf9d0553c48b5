# Release wheels with the compiled kernels, built and tested by cibuildwheel (its settings:
# [tool.cibuildwheel] in pyproject.toml), and the sdist, which installs without a compiler
# too (the numpy kernels). Runs on tags, by hand, and on changes to the build.
name: wheels

on:
  push:
    tags: ["v*"]
  pull_request:
    paths:
      - setup.py
      - pyproject.toml
      - src/accelcal/_kernels.c
      - src/accelcal/_kernels_py.py
      - src/accelcal/_kernel_path.py
      - .github/workflows/wheels.yml
  workflow_dispatch:

permissions:
  contents: read

jobs:
  wheels:
    name: wheels on ${{ matrix.os }}
    runs-on: ${{ matrix.os }}
    strategy:
      fail-fast: false
      matrix:
        # Linux x86_64 and aarch64 natively; macOS arm64 builds x86_64 too (tested under
        # Rosetta); Windows AMD64
        os: [ubuntu-latest, ubuntu-24.04-arm, macos-14, windows-latest]
    steps:
      - uses: actions/checkout@v4
      - uses: pypa/cibuildwheel@v3.3
      - uses: actions/upload-artifact@v4
        with:
          name: wheels-${{ matrix.os }}
          path: wheelhouse/*.whl

  sdist:
    name: sdist, installed without a C compiler
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.12"
      - run: pipx run build --sdist
      - name: install the sdist with the compiler hidden; the test suite on the numpy kernels
        run: |
          python -m venv /tmp/nocc
          CC=false /tmp/nocc/bin/pip install "$(echo dist/*.tar.gz)[test]"
          /tmp/nocc/bin/accelcal --version | tee version.txt
          grep -q "kernels: numpy; no compiled extension" version.txt
          (cd /tmp && /tmp/nocc/bin/accelcal demo > /dev/null)
          PATH="/tmp/nocc/bin:$PATH" /tmp/nocc/bin/python -m pytest -q -p no:cacheprovider \
            "$GITHUB_WORKSPACE/tests"
      - uses: actions/upload-artifact@v4
        with:
          name: sdist
          path: dist/*.tar.gz
