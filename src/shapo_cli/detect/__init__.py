"""The single-shot detector (ShAPO §3.1-3.2): RGB-D backbone + FPN, heads, targets, losses, decoding, training."""
