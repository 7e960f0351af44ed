"""Training runtimes (T2M-GPT VQ-VAE and GPT): losses, schedules, text encoders, checkpoints, trainers, CLI."""
