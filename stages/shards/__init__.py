"""Training shards: deterministic tar shard sets with offset indexes (see ``format``)."""
