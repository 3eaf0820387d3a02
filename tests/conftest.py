"""Test-wide settings."""

import os

# The CLI keeps JAX's compiled kernels in a persistent cache under ~/.cache; tests (in-process
# `main` calls and the CLI subprocesses they start) leave the user's cache and JAX config alone.
# test_cli's compile-cache test unsets this to check the cache itself.
os.environ["JAXRETRIEVE_NO_COMPILE_CACHE"] = "1"
