"""Data in CALVIN's dataset layout: CALVIN play data (collection :mod:`~susie_bench.collection.calvin`),
bridge-like WidowX demonstrations and video-only clips (:mod:`~susie_bench.collection.bridge`),
reading (:mod:`~susie_bench.data.calvin_dataset`, torch-free) and training samples
(:mod:`~susie_bench.data.torch_dataset`, :mod:`~susie_bench.data.bridge_dataset`, need torch)."""
