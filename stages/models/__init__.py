"""Neural models trained on motionpipe outputs (T2M-GPT VQ-VAE and GPT; parameter summaries)."""
