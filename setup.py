"""Build configuration beyond pyproject.toml: the optional compiled kernel.

pfep_graph/estimation/graph/_potter.c is the filtered history's per-epoch Potter
update (docs/design.md, "Exact elimination of the noise-free dynamics", the compiled
loop). It is optional: without a C compiler the build skips it and the same update
runs in Python (slower per epoch, the same covariances).
"""
from setuptools import Extension, setup

setup(ext_modules=[Extension("pfep_graph.estimation.graph._potter",
                             ["pfep_graph/estimation/graph/_potter.c"],
                             optional=True, extra_compile_args=["-O2"])])
