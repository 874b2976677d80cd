"""Registration of the topological methods (hmm, dual-hmm)."""
