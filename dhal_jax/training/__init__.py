"""Training: the pure step (``step``) and the host loop of a run (``loop``)."""
