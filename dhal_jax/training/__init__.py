"""Training: the pure step (``step``, ``update``) and the host loop of a run (``loop``)."""
