"""The compiled parts of the harness; everything else is declared in pyproject.toml."""

from setuptools import Extension, setup

# Bit-for-bit the arithmetic of the Python they replaced: no fused multiply-add, no fast-math.
FLAGS = ["-O2", "-ffp-contract=off", "-fno-fast-math"]

setup(
    ext_modules=[
        Extension("harness.fc._loop", ["harness/fc/_loop.c"], extra_compile_args=FLAGS),
        Extension("harness.imu._sample", ["harness/imu/_sample.c"], extra_compile_args=FLAGS),
    ]
)
