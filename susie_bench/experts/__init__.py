"""Scripted experts: privileged agents that plan from the simulator's state.

They follow the agent protocol (:mod:`susie_bench.agents.base`) and read the env they are
attached to. The collectors (:mod:`susie_bench.collection`) record them as play data and
demonstrations, the oracle goal images (:mod:`susie_bench.experts.calvin.oracle`) come from
them, and ``--agent scripted`` runs them as the benchmark's upper bound.

- :mod:`susie_bench.experts.calvin`: the 34 CALVIN tasks (:class:`~susie_bench.experts.calvin.ScriptedAgent`).
- :mod:`susie_bench.experts.widowx`: the WidowX scenes' tasks (:class:`~susie_bench.experts.widowx.WidowXExpert`).
"""
