"""The compiled parts of the harness; everything else is declared in pyproject.toml."""

from setuptools import Extension, setup

# Double arithmetic in source order, no fused multiply-add, no fast-math: a seeded flight repeats to the bit
# (tests/test_fc_flight.py, tests/test_imu_icm20602.py and tests/test_fc_core.py pin what the two compute).
FLAGS = ["-O2", "-ffp-contract=off", "-fno-fast-math"]

setup(
    ext_modules=[
        Extension("harness.fc._loop", ["harness/fc/_loop.c"], extra_compile_args=FLAGS),
        Extension("harness.imu._sample", ["harness/imu/_sample.c"], extra_compile_args=FLAGS),
    ]
)
