"""pedsafe application layer: CLI, trial server, storage, views and recordings."""
