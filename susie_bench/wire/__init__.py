"""The wire format of served policies: openpi's msgpack-numpy codec and the messages that
:mod:`susie_bench.serving` (the server) and :mod:`susie_bench.agents.remote` (the client agent)
exchange. Needs only numpy and msgpack."""
