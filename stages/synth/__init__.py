"""Synthetic raw datasets in each source's exact native format (``motionpipe synth``)."""
