"""Task suites: what an agent is asked to do, how success is judged, and in which order.

:mod:`susie_bench.tasks.calvin` holds CALVIN's 34 tasks and its long-horizon evaluation.
"""
