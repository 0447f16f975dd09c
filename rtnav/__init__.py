"""rtnav: batched round-trip vision-language navigation with reliability-aware route memory."""

__version__ = "0.1.0"
