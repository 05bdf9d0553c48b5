"""The compiled part of accelcal; everything else is declared in pyproject.toml."""

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext


class _BuildExt(build_ext):
    """No fused multiply-adds where the compiler would contract them (GCC and Clang do on
    some CPUs): the kernels then round as numpy does, on every machine."""

    def build_extensions(self):
        if self.compiler.compiler_type != "msvc":
            for ext in self.extensions:
                ext.extra_compile_args = [*ext.extra_compile_args, "-ffp-contract=off"]
        super().build_extensions()


setup(ext_modules=[Extension("accelcal._kernels", ["src/accelcal/_kernels.c"])],
      cmdclass={"build_ext": _BuildExt})
