# Optuna TPE over the NCP's learning rate at the drone benchmark's quick budget (240 steps of
# batch 8 x 32 frames at 72x128, Algorithm 1's chair sequences), the thesis's protocol: each
# trial's objective is its lowest train + validation loss. The thesis tuned its rates for
# 100 + 100 epochs (Table 4.1); this is the rate for the quick profile's budget.
#
#   flymimic drone benchmark --profile quick --dagger-rounds 0 --out runs/drone_benchmark
#   flymimic tune examples/drone_ncp_tune.yaml            # -> runs/drone_ncp_tune/
#   flymimic tune examples/drone_ncp_tune.yaml --report   # best trials, report/*.png
#
# The data are the benchmark's recordings and its Algorithm 1 set; the rest is what the
# benchmark's NCP trains with (its runs' config.yaml), so the benchmark's own NCP is the
# study's point at lr 2e-3.
name: drone_ncp_tune
seed: 0
model:
  name: ncp
  hparams:
    head: {height: 72, width: 128}
    output_scale: 3.0         # the drone task's wired-core settings (learn.training.CORE_HPARAMS)
    time_unit: 0.1
data:
  task: drone
  options:
    data: runs/drone_benchmark/data
    target: red_camping_chair
    height: 72
    width: 128
    cache: true
    synthetic: runs/drone_benchmark/synthetic_red_camping_chair
  window: 32
  shift: 16
  validation_split: 0.05      # of the recorded windows; Algorithm 1's are train-only
  train_only_sources: [synthetic]
  normalise_inputs: false
  normalise_targets: true
  batch_size: 8
objective:
  name: drone_mse
train:
  epochs: 4
  steps: 240
  lr: 2.0e-3
  lr_decay: 0.97              # Table 4.1 (a)
  warmup_steps: 50
  select_by: train
  threads: 1
tune:
  trials: 8
  startup_trials: 3
  sampler_seed: 0
  space:
    train.lr: {type: float, low: 3.0e-4, high: 1.0e-2, log: true}
    # held at the benchmark's values: only the rate is searched
    train.lr_decay: {type: categorical, choices: [0.97]}
    model.hparams.seed: {type: categorical, choices: [22224]}
