"""Topological SLAM with hidden Markov models (seed 004, DESIGN §1).

- :mod:`~slamkit.topological.hmm` — log-space HMM algorithms (forward, backward, Viterbi,
  Baum-Welch, online EM).
- :mod:`~slamkit.topological.quantise` — scan code books (k-means, affinity propagation).
- :mod:`~slamkit.topological.training` — states, transitions, transition points, emissions,
  the dual HMM, adding states.
- :mod:`~slamkit.topological.localise` — online decoding, dual agreement, odometry correction.
- :mod:`~slamkit.topological.planning` — Dijkstra over the transition graph.
- :mod:`~slamkit.topological.method` — the registered ``hmm`` / ``dual-hmm`` methods.
"""
