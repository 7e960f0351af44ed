"""Record and tensor schemas, skeletons."""
