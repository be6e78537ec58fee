# `dvc repro` regenerates every result from params.yaml and the code.
# Each stage lists the code it runs (the CLI wrapper included) and the params it reads.
# Every output is `cache: false`: git carries the results, so a fresh clone's `dvc status`
# is clean and a variant (`dvc exp run -S ...`) reruns only the stages it touches. Wall
# times (timing.json, wall.csv) are in .dvcignore: they differ between identical runs and
# must not change a hash.
stages:
  baseline:
    foreach: ${baseline.controllers}
    do:
      cmd: cpreplicate baseline --controller ${item}
      deps:
        - cpreplicate/__main__.py
        - cpreplicate/cli.py
        - cpreplicate/analysis/__init__.py
        - cpreplicate/analysis/stats.py
        - cpreplicate/dataio/__init__.py
        - cpreplicate/dataio/config.py
        - cpreplicate/dataio/files.py
        - cpreplicate/dataio/formats/__init__.py
        - cpreplicate/dataio/formats/checkpoint.py
        - cpreplicate/dataio/formats/core.py
        - cpreplicate/dataio/formats/evals.py
        - cpreplicate/dataio/formats/runs.py
        - cpreplicate/dataio/formats/sensitivity.py
        - cpreplicate/dataio/yamlfile.py
        - cpreplicate/errors.py
        - cpreplicate/options.py
        - cpreplicate/signals.py
        - cpreplicate/stages/__init__.py
        - cpreplicate/stages/baseline.py
        - cpreplicate/task/__init__.py
        - cpreplicate/task/cartpole.py
        - cpreplicate/task/controllers.py
        - cpreplicate/task/episodes.py
        - cpreplicate/task/physics.py
      params:
        - baseline.trials
        - baseline.seed
      outs:
        - data/baseline/${item}/metrics.json:
            cache: false
        - data/baseline/${item}/returns.csv:
            cache: false

  train:
    foreach: ${train.gammas}
    do:
      cmd: cpreplicate train --gamma ${item}
      deps:
        - cpreplicate/__main__.py
        - cpreplicate/cli.py
        - cpreplicate/dataio/__init__.py
        - cpreplicate/dataio/config.py
        - cpreplicate/dataio/files.py
        - cpreplicate/dataio/formats/__init__.py
        - cpreplicate/dataio/formats/checkpoint.py
        - cpreplicate/dataio/formats/core.py
        - cpreplicate/dataio/formats/evals.py
        - cpreplicate/dataio/formats/runs.py
        - cpreplicate/dataio/formats/sensitivity.py
        - cpreplicate/dataio/torchfile.py
        - cpreplicate/dataio/yamlfile.py
        - cpreplicate/engine/__init__.py
        - cpreplicate/engine/backprop.py
        - cpreplicate/engine/batch.py
        - cpreplicate/engine/checkpoints.py
        - cpreplicate/engine/compiled.py
        - cpreplicate/engine/executors.py
        - cpreplicate/engine/outputs.py
        - cpreplicate/engine/raysession.py
        - cpreplicate/engine/reinforce.py
        - cpreplicate/engine/rows.py
        - cpreplicate/engine/shards.py
        - cpreplicate/engine/stops.py
        - cpreplicate/engine/streams.py
        - cpreplicate/engine/update.py
        - cpreplicate/errors.py
        - cpreplicate/options.py
        - cpreplicate/signals.py
        - cpreplicate/task/__init__.py
        - cpreplicate/task/cartpole.py
        - cpreplicate/task/physics.py
      params:
        - train.seeds
        - train.gamma1_seeds
        - train.optimizer
        - train.lr
        - train.normalize_returns
        - train.discount_weights
        - train.dropout
        - train.max_episodes
        - train.stop
        - train.threads
        - train.backend
        - train.dtype
      outs:
        - data/train/gamma-${item}:
            cache: false

  evaluate:
    foreach: ${train.gammas}
    do:
      cmd: cpreplicate evaluate --gamma ${item}
      deps:
        - cpreplicate/__main__.py
        - cpreplicate/cli.py
        - cpreplicate/analysis/__init__.py
        - cpreplicate/analysis/stats.py
        - cpreplicate/dataio/__init__.py
        - cpreplicate/dataio/config.py
        - cpreplicate/dataio/files.py
        - cpreplicate/dataio/formats/__init__.py
        - cpreplicate/dataio/formats/checkpoint.py
        - cpreplicate/dataio/formats/core.py
        - cpreplicate/dataio/formats/evals.py
        - cpreplicate/dataio/formats/runs.py
        - cpreplicate/dataio/formats/sensitivity.py
        - cpreplicate/dataio/rundirs.py
        - cpreplicate/dataio/yamlfile.py
        - cpreplicate/engine/__init__.py
        - cpreplicate/engine/backprop.py
        - cpreplicate/engine/compiled.py
        - cpreplicate/engine/policy.py
        - cpreplicate/engine/trials.py
        - cpreplicate/errors.py
        - cpreplicate/options.py
        - cpreplicate/signals.py
        - cpreplicate/stages/__init__.py
        - cpreplicate/stages/evaluate.py
        - cpreplicate/task/__init__.py
        - cpreplicate/task/cartpole.py
        - cpreplicate/task/episodes.py
        - cpreplicate/task/physics.py
        - data/train/gamma-${item}
      params:
        - evaluate.trials
        - evaluate.mode
        - evaluate.seed
      outs:
        - data/eval/gamma-${item}.json:
            cache: false

  # The fresh seed set (report.fresh_seeds; issue 21, item 7): the same training, on seeds
  # disjoint from train.seeds at every gamma, so each population verdict can be recomputed on
  # seeds it has not seen. A learner does not depend on its batch-mates, so the first set's
  # results are the same whether or not these train.
  train-fresh:
    foreach: ${train.gammas}
    do:
      cmd: cpreplicate train --gamma ${item} --seed-set fresh
      deps:
        - cpreplicate/__main__.py
        - cpreplicate/cli.py
        - cpreplicate/dataio/__init__.py
        - cpreplicate/dataio/config.py
        - cpreplicate/dataio/files.py
        - cpreplicate/dataio/formats/__init__.py
        - cpreplicate/dataio/formats/checkpoint.py
        - cpreplicate/dataio/formats/core.py
        - cpreplicate/dataio/formats/evals.py
        - cpreplicate/dataio/formats/runs.py
        - cpreplicate/dataio/formats/sensitivity.py
        - cpreplicate/dataio/torchfile.py
        - cpreplicate/dataio/yamlfile.py
        - cpreplicate/engine/__init__.py
        - cpreplicate/engine/backprop.py
        - cpreplicate/engine/batch.py
        - cpreplicate/engine/checkpoints.py
        - cpreplicate/engine/compiled.py
        - cpreplicate/engine/executors.py
        - cpreplicate/engine/outputs.py
        - cpreplicate/engine/raysession.py
        - cpreplicate/engine/reinforce.py
        - cpreplicate/engine/rows.py
        - cpreplicate/engine/shards.py
        - cpreplicate/engine/stops.py
        - cpreplicate/engine/streams.py
        - cpreplicate/engine/update.py
        - cpreplicate/errors.py
        - cpreplicate/options.py
        - cpreplicate/signals.py
        - cpreplicate/task/__init__.py
        - cpreplicate/task/cartpole.py
        - cpreplicate/task/physics.py
      params:
        - train.seeds
        - report.fresh_seeds
        - report.fresh_gamma1_seeds
        - train.gamma1_seeds
        - train.optimizer
        - train.lr
        - train.normalize_returns
        - train.discount_weights
        - train.dropout
        - train.max_episodes
        - train.stop
        - train.threads
        - train.backend
        - train.dtype
      outs:
        - data/fresh/train/gamma-${item}:
            cache: false

  evaluate-fresh:
    foreach: ${train.gammas}
    do:
      cmd: cpreplicate evaluate --train-dir data/fresh/train/gamma-${item} --out data/fresh/eval/gamma-${item}.json
      deps:
        - cpreplicate/__main__.py
        - cpreplicate/cli.py
        - cpreplicate/analysis/__init__.py
        - cpreplicate/analysis/stats.py
        - cpreplicate/dataio/__init__.py
        - cpreplicate/dataio/config.py
        - cpreplicate/dataio/files.py
        - cpreplicate/dataio/formats/__init__.py
        - cpreplicate/dataio/formats/checkpoint.py
        - cpreplicate/dataio/formats/core.py
        - cpreplicate/dataio/formats/evals.py
        - cpreplicate/dataio/formats/runs.py
        - cpreplicate/dataio/formats/sensitivity.py
        - cpreplicate/dataio/rundirs.py
        - cpreplicate/dataio/yamlfile.py
        - cpreplicate/engine/__init__.py
        - cpreplicate/engine/backprop.py
        - cpreplicate/engine/compiled.py
        - cpreplicate/engine/policy.py
        - cpreplicate/engine/trials.py
        - cpreplicate/errors.py
        - cpreplicate/options.py
        - cpreplicate/signals.py
        - cpreplicate/stages/__init__.py
        - cpreplicate/stages/evaluate.py
        - cpreplicate/task/__init__.py
        - cpreplicate/task/cartpole.py
        - cpreplicate/task/episodes.py
        - cpreplicate/task/physics.py
        - data/fresh/train/gamma-${item}
      params:
        - evaluate.trials
        - evaluate.mode
        - evaluate.seed
      outs:
        - data/fresh/eval/gamma-${item}.json:
            cache: false

  leader:
    cmd: cpreplicate leader
    deps:
      - cpreplicate/__main__.py
      - cpreplicate/cli.py
      - cpreplicate/analysis/__init__.py
      - cpreplicate/analysis/stats.py
      - cpreplicate/dataio/__init__.py
      - cpreplicate/dataio/config.py
      - cpreplicate/dataio/files.py
      - cpreplicate/dataio/formats/__init__.py
      - cpreplicate/dataio/formats/checkpoint.py
      - cpreplicate/dataio/formats/core.py
      - cpreplicate/dataio/formats/evals.py
      - cpreplicate/dataio/formats/runs.py
      - cpreplicate/dataio/formats/sensitivity.py
      - cpreplicate/dataio/rundata.py
      - cpreplicate/dataio/rundirs.py
      - cpreplicate/dataio/yamlfile.py
      - cpreplicate/engine/__init__.py
      - cpreplicate/engine/backprop.py
      - cpreplicate/engine/compiled.py
      - cpreplicate/engine/jobs.py
      - cpreplicate/engine/policy.py
      - cpreplicate/engine/raysession.py
      - cpreplicate/engine/reference.py
      - cpreplicate/engine/stops.py
      - cpreplicate/engine/streams.py
      - cpreplicate/engine/trials.py
      - cpreplicate/errors.py
      - cpreplicate/options.py
      - cpreplicate/signals.py
      - cpreplicate/stages/__init__.py
      - cpreplicate/stages/leader.py
      - cpreplicate/task/__init__.py
      - cpreplicate/task/cartpole.py
      - cpreplicate/task/episodes.py
      - cpreplicate/task/physics.py
    params:
      - leader
      - train.seeds
      - train.lr
      - evaluate.trials
      - evaluate.seed
    outs:
      - data/leader:
          cache: false

  # One stage for the whole grid, not one per cell: its learners train in one batch across
  # cells and gammas (benchmarks/results.md: 100 learners in a batch run 2.2 times the
  # per-learner speed of 10), and the best cell at gamma = 1, which the second round sweeps,
  # is only known once every cell has run. So is the winning (cell, rule), which a third round
  # retrains with the default cell on fresh seeds (sensitivity.fresh_seeds, after the study's)
  # to confirm it or not (scores.json `fresh`). An interrupted study resumes from its work in
  # data/.sensitivity.ckpt, round by round and episode by episode.
  sensitivity:
    cmd: cpreplicate sensitivity
    deps:
      - cpreplicate/__main__.py
      - cpreplicate/cli.py
      - cpreplicate/analysis/__init__.py
      - cpreplicate/analysis/checks.py
      - cpreplicate/analysis/claims.py
      - cpreplicate/analysis/comparisons.py
      - cpreplicate/analysis/loading.py
      - cpreplicate/analysis/prose.py
      - cpreplicate/analysis/single_run.py
      - cpreplicate/analysis/stats.py
      - cpreplicate/analysis/study.py
      - cpreplicate/analysis/study_text.py
      - cpreplicate/analysis/verdict.py
      - cpreplicate/dataio/__init__.py
      - cpreplicate/dataio/config.py
      - cpreplicate/dataio/files.py
      - cpreplicate/dataio/formats/__init__.py
      - cpreplicate/dataio/formats/checkpoint.py
      - cpreplicate/dataio/formats/core.py
      - cpreplicate/dataio/formats/evals.py
      - cpreplicate/dataio/formats/runs.py
      - cpreplicate/dataio/formats/sensitivity.py
      - cpreplicate/dataio/rundata.py
      - cpreplicate/dataio/rundirs.py
      - cpreplicate/dataio/torchfile.py
      - cpreplicate/dataio/yamlfile.py
      - cpreplicate/engine/__init__.py
      - cpreplicate/engine/backprop.py
      - cpreplicate/engine/batch.py
      - cpreplicate/engine/checkpoints.py
      - cpreplicate/engine/compiled.py
      - cpreplicate/engine/executors.py
      - cpreplicate/engine/outputs.py
      - cpreplicate/engine/policy.py
      - cpreplicate/engine/raysession.py
      - cpreplicate/engine/reinforce.py
      - cpreplicate/engine/rows.py
      - cpreplicate/engine/shards.py
      - cpreplicate/engine/stops.py
      - cpreplicate/engine/streams.py
      - cpreplicate/engine/trials.py
      - cpreplicate/engine/update.py
      - cpreplicate/errors.py
      - cpreplicate/options.py
      - cpreplicate/signals.py
      - cpreplicate/stages/__init__.py
      - cpreplicate/stages/sensitivity.py
      - cpreplicate/task/__init__.py
      - cpreplicate/task/cartpole.py
      - cpreplicate/task/episodes.py
      - cpreplicate/task/physics.py
      - paper/published.yaml
      - paper/reference_timing.json
    params:
      - sensitivity
      - train.gammas
      - train.optimizer
      - train.lr
      - train.normalize_returns
      - train.discount_weights
      - train.dropout
      - train.threads
      - train.backend
      - train.dtype
      - evaluate.trials
      - evaluate.seed
      - report.confidence
      - report.reference_timing
      - report.published
    outs:
      - data/sensitivity/runs:
          cache: false
      - data/sensitivity/pilot.json:
          cache: false
      - data/sensitivity/evals.json:
          cache: false
      - data/sensitivity/scores.json:
          cache: false

  figures:
    cmd: cpreplicate figures
    deps:
      - cpreplicate/__main__.py
      - cpreplicate/cli.py
      - cpreplicate/analysis/__init__.py
      - cpreplicate/analysis/claims.py
      - cpreplicate/analysis/loading.py
      - cpreplicate/analysis/stats.py
      - cpreplicate/analysis/verdict.py
      - cpreplicate/dataio/__init__.py
      - cpreplicate/dataio/config.py
      - cpreplicate/dataio/files.py
      - cpreplicate/dataio/formats/__init__.py
      - cpreplicate/dataio/formats/checkpoint.py
      - cpreplicate/dataio/formats/core.py
      - cpreplicate/dataio/formats/evals.py
      - cpreplicate/dataio/formats/runs.py
      - cpreplicate/dataio/formats/sensitivity.py
      - cpreplicate/dataio/rundata.py
      - cpreplicate/dataio/rundirs.py
      - cpreplicate/dataio/yamlfile.py
      - cpreplicate/errors.py
      - cpreplicate/options.py
      - cpreplicate/signals.py
      - cpreplicate/stages/__init__.py
      - cpreplicate/stages/figures/__init__.py
      - cpreplicate/stages/figures/panels.py
      - cpreplicate/task/__init__.py
      - cpreplicate/task/cartpole.py
      - paper/published.yaml
      - data/train
      - data/eval
      - data/baseline
      - data/leader
      - data/sensitivity/scores.json
    params:
      - train.gammas
      - baseline.controllers
      - leader.configs
      - leader.reference_seeds
      - report.published
      - figures.window
    outs:
      - paper/figures:
          cache: false
      - data/plots:
          cache: false

  report:
    cmd: cpreplicate report
    deps:
      - cpreplicate/__main__.py
      - cpreplicate/cli.py
      - cpreplicate/analysis/__init__.py
      - cpreplicate/analysis/checks.py
      - cpreplicate/analysis/claims.py
      - cpreplicate/analysis/comparisons.py
      - cpreplicate/analysis/gather.py
      - cpreplicate/analysis/loading.py
      - cpreplicate/analysis/prose.py
      - cpreplicate/analysis/provenance.py
      - cpreplicate/analysis/seeds.py
      - cpreplicate/analysis/single_run.py
      - cpreplicate/analysis/stability.py
      - cpreplicate/analysis/stats.py
      - cpreplicate/analysis/study.py
      - cpreplicate/analysis/study_section.py
      - cpreplicate/analysis/study_text.py
      - cpreplicate/analysis/tables.py
      - cpreplicate/analysis/verdict.py
      - cpreplicate/dataio/__init__.py
      - cpreplicate/dataio/config.py
      - cpreplicate/dataio/files.py
      - cpreplicate/dataio/formats/__init__.py
      - cpreplicate/dataio/formats/checkpoint.py
      - cpreplicate/dataio/formats/core.py
      - cpreplicate/dataio/formats/evals.py
      - cpreplicate/dataio/formats/runs.py
      - cpreplicate/dataio/formats/sensitivity.py
      - cpreplicate/dataio/rundata.py
      - cpreplicate/dataio/rundirs.py
      - cpreplicate/dataio/yamlfile.py
      - cpreplicate/errors.py
      - cpreplicate/options.py
      - cpreplicate/signals.py
      - cpreplicate/stages/__init__.py
      - cpreplicate/stages/report.py
      - cpreplicate/task/__init__.py
      - cpreplicate/task/cartpole.py
      - cpreplicate/fingerprints.json
      - paper/published.yaml
      - paper/errata.yaml
      - paper/reference_timing.json
      - paper/templates
      - paper/figures
      - data/train
      - data/eval
      - data/baseline
      - data/leader
      - data/sensitivity/scores.json
      - data/fresh
    params:
      - train
      - evaluate
      - report
    outs:
      - paper/report.md:
          cache: false
      - paper/report.tex:
          cache: false
      # the per-seed tables (the report's Appendix A points there)
      - paper/seeds.md:
          cache: false
      - paper/seeds.tex:
          cache: false
    # a small file per gamma and the verdict tally: `dvc metrics show` fits 120 columns
    metrics:
      - paper/metrics:
          cache: false

# `dvc plots show` (offline: .dvc/config points it at .dvc/plots/offline.html, which carries
# Vega itself) overlays the gammas; paper/figures/ has the same curves as PNG and PDF.
plots:
  - learning-curves:
      title: "REINFORCE: episode length, median over seeds of the moving average"
      x: episode
      x_label: episode
      y_label: steps
      y:
        data/plots/gamma-1.0.csv: median_sma
        data/plots/gamma-0.99.csv: median_sma
        data/plots/gamma-0.95.csv: median_sma
        data/plots/gamma-0.9.csv: median_sma
        data/plots/gamma-0.75.csv: median_sma
        data/plots/gamma-0.5.csv: median_sma
        data/plots/gamma-0.25.csv: median_sma
        data/plots/gamma-0.1.csv: median_sma
  - solved-by-episode:
      title: "Share of seeds that met Gym's rule, by episodes trained"
      x: episode
      x_label: episodes trained
      y_label: share of seeds
      y:
        data/plots/solved.csv: [gamma-1.0, gamma-0.99, gamma-0.95, gamma-0.9, gamma-0.75, gamma-0.5, gamma-0.25, gamma-0.1]
