"""Play data in CALVIN's dataset layout: collection (:mod:`~susie_bench.data.collect`), reading
(:mod:`~susie_bench.data.calvin_dataset`, torch-free) and training samples
(:mod:`~susie_bench.data.torch_dataset`, needs torch)."""
