"""The one compiled part: the master's macro-step loop in C (orchestrator/_steps.c).

Optional: where it cannot be compiled (no C compiler), the install goes on and the master runs
its Python loop, with the same results (orchestrator.stepper). Everything else is in
pyproject.toml.
"""

import sys

from setuptools import Extension, setup

# no fused multiply-add: the loop's times must be Python's start + k * h to the bit
flags = [] if sys.platform == "win32" else ["-ffp-contract=off"]

setup(
    ext_modules=[
        Extension("orchestrator._steps", ["orchestrator/_steps.c"], extra_compile_args=flags, optional=True)
    ]
)
