"""The package's version stamp: one home (pyproject.toml reads `__version__` from here), imported wherever
results are labelled or cached."""

__version__ = "0.1.0"

#: Bumped whenever a change alters computed numbers (physics or numerics): it is part of every
#: sweep-store and speed-map cache key, so stale cached results are never reused.
MODEL_REVISION = "m9"

#: The stamp written into results and cache keys: package version + model revision.
VERSION_STAMP = f"{__version__}+{MODEL_REVISION}"
