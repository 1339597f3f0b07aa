"""The ergocover benchmark suite: ``python -m benchmarks`` (run from the repository root).

Every case reports the median and the spread (quartiles, min and max) over repeats, and where it
makes sense the same work done by the straightforward tensor reference of
:mod:`benchmarks.naive`, in the same process and run, with the speed-up as a ratio. The table is
printed and written to ``benchmarks/results.json``. Timings never go into the test suite.
"""
