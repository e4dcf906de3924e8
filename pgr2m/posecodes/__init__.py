"""The pose parser (paper Sec. III-B): 70 pose categories, 392 pose codes."""
