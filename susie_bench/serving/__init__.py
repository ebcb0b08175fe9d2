"""Serving agents to clients elsewhere, in openpi's policy protocol (see :mod:`susie_bench.wire`)."""

from susie_bench.serving.server import PolicyServer, describe_served

__all__ = ["PolicyServer", "describe_served"]
