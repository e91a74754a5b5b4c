"""Tools run beside the app, not shipped with it: the load it is measured under (``tools.load``)
and the live loop's jitter benchmark (``python -m tools.live_bench``)."""
