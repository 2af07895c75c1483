"""The certificate of every answer: independent checks, proven lower bounds, β intervals."""
