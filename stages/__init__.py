"""Stage code: small pure functions with declarations (see ``pipeline.stage``)."""
