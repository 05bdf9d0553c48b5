"""The compiled part of accelcal; everything else is declared in pyproject.toml."""

from setuptools import Extension, setup

setup(ext_modules=[Extension("accelcal._kernels", ["src/accelcal/_kernels.c"])])
