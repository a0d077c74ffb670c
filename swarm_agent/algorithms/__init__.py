"""Search algorithms and the plugin interface they share."""
