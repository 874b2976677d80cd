"""Topological SLAM with hidden Markov models (Fuentes, Savage & Contreras).

- :mod:`~slamkit.topological.hmm` — HMM algorithms (forward, backward, Viterbi in log space;
  Baum-Welch in scaled probabilities over batches, for HMMs sharing A; online EM).
- :mod:`~slamkit.topological.quantise` — scan code books (k-means, affinity propagation).
- :mod:`~slamkit.topological.training` — states, transitions, transition points, emissions,
  the dual HMM, Baum-Welch on odometry-labelled runs, online refinement, adding states.
- :mod:`~slamkit.topological.localise` — online decoding, dual agreement, odometry correction.
- :mod:`~slamkit.topological.planning` — Dijkstra over the transition graph.
- :mod:`~slamkit.topological.method` — the registered ``hmm`` / ``dual-hmm`` methods.
"""
