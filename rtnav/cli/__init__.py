"""The `rtnav` command line."""
