"""The one compiled part: the master's macro-step loop in C (orchestrator/engine/_steps.c).

Optional: where it cannot be compiled (no C compiler), the install goes on and the master runs
its Python loop, with the same results (orchestrator.engine.stepper). Everything else is in
pyproject.toml.
"""

import hashlib
import sys
from pathlib import Path

from setuptools import Extension, setup

SOURCE = "orchestrator/engine/_steps.c"
# no fused multiply-add: the loop's times must be Python's start + k * h to the bit
flags = [] if sys.platform == "win32" else ["-ffp-contract=off"]
# the source's SHA-256, compiled into the extension: orchestrator.engine.stepper runs it only beside that
# source (an editable install does not rebuild the extension when the file changes)
digest = hashlib.sha256((Path(__file__).parent / SOURCE).read_bytes()).hexdigest()

setup(
    ext_modules=[
        Extension(
            "orchestrator.engine._steps",
            [SOURCE],
            define_macros=[("STEPS_SOURCE_DIGEST", digest)],
            extra_compile_args=flags,
            optional=True,
        )
    ]
)
