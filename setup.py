"""The compiled kernels (``crowdtrack._native``); everything else is in
pyproject.toml. ``pip install -e .`` builds them with the machine's C compiler, against
numpy's C API (numpy is a build requirement)."""

import numpy
from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "crowdtrack._native",
            ["shared/_native.c"],
            include_dirs=[numpy.get_include()],
            # no FMA contraction and no fast-math: every process computes the same bits
            extra_compile_args=["-O3", "-ffp-contract=off", "-fno-math-errno", "-std=c11"],
        )
    ]
)
