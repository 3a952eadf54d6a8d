"""Studies: the measurements behind docs/results.md and the tuning of the defaults, each a ``python -m
orientrack.benchmarks.studies.NAME`` script. Not part of the library: nothing outside this package imports them."""
