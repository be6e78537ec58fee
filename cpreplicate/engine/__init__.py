"""The training engine: the batched REINFORCE learner (streams, rows, update, stops, batch,
checkpoints, shards, outputs, reinforce), its compiled kernels, the executors that run
its shards, the evaluation trials, and the checks of its arithmetic (gradcheck,
reference). Imports the layers below it only: dataio, task, errors, signals."""
