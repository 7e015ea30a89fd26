"""Build of kinchain's optional compiled kernels (everything else is in pyproject.toml).

The extension is optional: when no C compiler is available the build carries on without it
and kinchain uses its pure numpy path (see bench/README.md)."""

import sys

try:
    import numpy
except ImportError:  # only without build isolation; pyproject.toml asks for numpy
    numpy = None

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext


class build_ext_and_bytecode(build_ext):
    """The extension, then, for an editable (in-place) install, the package's bytecode.

    pip byte-compiles a regular install's modules; an editable install leaves the sources in
    src/ without any, and where ``PYTHONDONTWRITEBYTECODE`` is set (as on some shared machines and
    containers) every ``kinchain`` command then compiles each module it imports, every time: about
    a third of ``kinchain fk``'s start-up. Python still reads bytecode there, and recompiles a
    module whose source has changed since (its timestamp is in the file).
    """

    def run(self) -> None:
        super().run()
        if self.inplace or getattr(self, "editable_mode", False):
            import compileall
            import os

            compileall.compile_dir(os.path.join(os.path.dirname(os.path.abspath(__file__)), "src", "kinchain"),
                                   quiet=1)

# -fopenmp-simd honours the kernels' `omp simd` loops (no OpenMP runtime is linked);
# -fno-trapping-math lets the branch-free sin/cos vectorise (no FP traps are ever enabled);
# -ffp-contract=off keeps every instruction set, vector lane and code path rounding alike, so
# that a batched call equals the loop over its configurations bit for bit.
args = [] if sys.platform == "win32" else [
    "-O3", "-fopenmp-simd", "-DKC_OMP_SIMD", "-fno-trapping-math", "-ffp-contract=off",
]

ext_modules = [] if numpy is None else [
    Extension(
        "kinchain.kinematics._ckernels",
            sources=["src/kinchain/kinematics/_ckernels.c"],
            include_dirs=[numpy.get_include()],
            extra_compile_args=args,
            depends=["src/kinchain/kinematics/_ckernels_impl.h", "src/kinchain/kinematics/_ckernels_closed.h",
                     "src/kinchain/kinematics/_ckernels_api.h"],
            optional=True,
        )
]

setup(ext_modules=ext_modules, cmdclass={"build_ext": build_ext_and_bytecode})
