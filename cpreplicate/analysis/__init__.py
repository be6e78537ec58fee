"""The analysis layer: every claim of paper/published.yaml judged against the data.

- verdict: the vocabulary (labels, claim kinds, checks), thresholds and `Verdict`
- single_run, checks, comparisons: the pure checks (numbers in, a Verdict out; checks
  re-exports single_run's)
- prose: how numbers are written in verdicts
- claims: the schema of published.yaml and the one dispatcher, `decide`
- gather: a claim's data from the data tree (the report's evidence)
- seeds: the per-seed tables the report shows beside the verdicts
- stability: each population verdict decided again on the fresh seeds and on seed-bootstrap
  resamples (a verdict that flips on fresh seeds is undetermined)
- tables, provenance: the report's tables, and where the report came from (code state,
  versions, errata)
- loading: published.yaml and the reference-loop timing, read and validated once
- study: the sensitivity study's scoring (its evidence: one cell under one stop rule)

The statistics underneath are cpreplicate.analysis.stats (shared with the stages).
"""
