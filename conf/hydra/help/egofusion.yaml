# `python train.py --help` (and eval.py): a short header, the config groups, three examples.
# The full config is one flag away (--cfg job), so it is not printed here.
app_name: ${hydra.job.name}

header: |
  egofusion ${hydra.help.app_name}: 3-DoF egomotion (dx, dz, dyaw) from RGB, optical flow
  and depth, fused early, intermediate or late (PyTorch Lightning + Hydra). With no
  arguments, train.py trains intermediate fusion on the embedded synthetic KITTI world,
  tests on sequences 09 and 10 against the baselines, and writes outputs/<date>/<time>/
  (checkpoints, metrics.json, predictions, plots, TensorBoard events).

footer: |
  Examples:
    python train.py                                    # the main job (CPU, synthetic world)
    python train.py -m optimizer=adamw,sgd seed=1,2    # a 4-job multirun
    python train.py -m hparams_search=optuna           # an Optuna study
  Then: tensorboard --logdir outputs; python eval.py ckpt_path=<run>/checkpoints/best.ckpt
  Full config: python train.py --cfg job; Hydra's own flags: --hydra-help

template: |
  ${hydra.help.header}
  Config groups (override with group=option, any key with key=value):

  $APP_CONFIG_GROUPS

  ${hydra.help.footer}
