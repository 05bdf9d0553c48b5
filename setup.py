"""The compiled part of accelcal; everything else is declared in pyproject.toml.

The extension is optional: where no C compiler is found (most Windows machines), the build
says so and installs accelcal without it, and the still detector runs its numpy kernels
(`accelcal._kernels_py`: the same results to the bit, slower; `accelcal --version` says
which). Release wheels carry the compiled kernels (cibuildwheel, pyproject.toml), and
``ACCELCAL_REQUIRE_KERNELS=1`` makes a failed build an error (for building them).
"""

import os
import sys

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext
from setuptools.errors import CCompilerError, ExecError, PlatformError

_BUILD_ERRORS = (CCompilerError, ExecError, PlatformError, OSError)


class _BuildExt(build_ext):
    """No fused multiply-adds where the compiler would contract them (GCC and Clang do on
    some CPUs): the kernels then round as numpy does, on every machine. A build that fails
    for want of a compiler leaves the numpy kernels in charge."""

    def run(self):
        try:
            super().run()
        except _BUILD_ERRORS as exc:  # no compiler at all (e.g. no MSVC on Windows)
            self._without(exc)
            self.extensions = []

    def build_extensions(self):
        if self.compiler.compiler_type != "msvc":
            for ext in self.extensions:
                ext.extra_compile_args = [*ext.extra_compile_args, "-ffp-contract=off"]
        self._failed = []
        super().build_extensions()
        # the steps after the build (the in-place copy, the outputs) skip what failed
        self.extensions = [ext for ext in self.extensions if ext not in self._failed]

    def build_extension(self, ext):
        try:
            super().build_extension(ext)
        except _BUILD_ERRORS as exc:  # the compiler or the linker failed
            self._without(exc)
            self._failed.append(ext)

    @staticmethod
    def _without(exc):
        if os.environ.get("ACCELCAL_REQUIRE_KERNELS", "").strip() not in ("", "0"):
            raise exc
        print(f"WARNING: accelcal's C extension (accelcal._kernels) was not built: {exc}\n"
              "WARNING: installing accelcal without it; the still detector runs its numpy "
              "kernels (the same results, slower). For the compiled ones install a C "
              "compiler and reinstall (`accelcal --version` says which are in use).",
              file=sys.stderr)


setup(ext_modules=[Extension("accelcal._kernels", ["src/accelcal/_kernels.c"])],
      cmdclass={"build_ext": _BuildExt})
