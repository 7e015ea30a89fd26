"""Build of kinchain's optional compiled kernels (everything else is in pyproject.toml).

The extension is optional: when no C compiler is available the build carries on without it
and kinchain uses its pure numpy path (see bench/README.md)."""

import sys

try:
    import numpy
except ImportError:  # only without build isolation; pyproject.toml asks for numpy
    numpy = None

from setuptools import Extension, setup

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
            depends=["src/kinchain/kinematics/_ckernels_impl.h", "src/kinchain/kinematics/_ckernels_closed.h"],
            optional=True,
        )
]

setup(ext_modules=ext_modules)
