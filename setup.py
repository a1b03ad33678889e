"""The compiled kernels (``crowdtrack._native``); everything else is in
pyproject.toml. ``pip install -e .`` builds them with the machine's C compiler."""

from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "crowdtrack._native",
            ["shared/_native.c"],
            # no FMA contraction and no fast-math: every process computes the same bits
            extra_compile_args=["-O3", "-ffp-contract=off", "-fno-math-errno", "-std=c11"],
        )
    ]
)
