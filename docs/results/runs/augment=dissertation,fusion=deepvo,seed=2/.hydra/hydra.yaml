hydra:
  run:
    dir: outputs/reproduce/runs/augment=dissertation,fusion=deepvo,seed=2
  sweep:
    dir: outputs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S.%f}-${pid:}
    subdir: ${hydra:job.num}_${hydra:job.override_dirname}
  launcher:
    _target_: hydra._internal.core_plugins.basic_launcher.BasicLauncher
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params: null
  help:
    app_name: ${hydra.job.name}
    header: 'egofusion ${hydra.help.app_name}: 3-DoF egomotion (dx, dz, dyaw) from
      RGB, optical flow

      and depth, fused early, intermediate or late (PyTorch Lightning + Hydra). With
      no

      arguments, train.py trains intermediate fusion on the embedded synthetic KITTI
      world,

      tests on sequences 09 and 10 against the baselines, and writes outputs/<date>/<time>/

      (checkpoints, metrics.json, predictions, plots, TensorBoard events).

      '
    footer: "Examples:\n  python train.py                                    # the\
      \ main job (CPU, synthetic world)\n  python train.py -m optimizer=adamw,sgd\
      \ seed=1,2    # a 4-job multirun\n  python train.py -m hparams_search=optuna\
      \           # an Optuna study\nThen: tensorboard --logdir outputs; python eval.py\
      \ ckpt_path=<run>/checkpoints/best.ckpt\nFull config: python train.py --cfg\
      \ job; Hydra's own flags: --hydra-help\n"
    template: '${hydra.help.header}

      Config groups (override with group=option, any key with key=value):


      $APP_CONFIG_GROUPS


      ${hydra.help.footer}

      '
  hydra_help:
    template: 'Hydra (${hydra.runtime.version})

      See https://hydra.cc for more info.


      == Flags ==

      $FLAGS_HELP


      == Configuration groups ==

      Compose your configuration from those groups (For example, append hydra/job_logging=disabled
      to command line)


      $HYDRA_CONFIG_GROUPS


      Use ''--cfg hydra'' to Show the Hydra config.

      '
    hydra_help: ???
  hydra_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][HYDRA] %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    loggers:
      logging_example:
        level: DEBUG
    disable_existing_loggers: false
  job_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
      file:
        class: logging.FileHandler
        formatter: simple
        filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
    root:
      level: INFO
      handlers:
      - console
      - file
    disable_existing_loggers: false
  env: {}
  mode: RUN
  searchpath: []
  callbacks: {}
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra.run.dir='outputs/reproduce/runs/augment=dissertation,fusion=deepvo,seed=2'
    - hydra.mode=RUN
    task:
    - fusion=deepvo
    - augment=dissertation
    - seed=2
    - threads=1
  job:
    name: train
    chdir: false
    override_dirname: augment=dissertation,fusion=deepvo,seed=2,threads=1
    id: ???
    num: ???
    config_name: config
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys:
        - data.root
        - data.cache_dir
        - ckpt_path
        - resume
        - hparams_search
        - experiment
        - study
        - trainer.max_epochs
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: <checkout>
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: <checkout>/conf
      schema: file
      provider: main
    - path: <checkout>/sweeps
      schema: file
      provider: egofusion-sweeps
    - path: ''
      schema: structured
      provider: schema
    output_dir: .
    choices:
      hparams_search: null
      experiment: null
      logger: tensorboard
      trainer: cpu
      scheduler: plateau
      optimizer: adamw
      callbacks: default
      loss: pose
      temporal: none
      fusion: deepvo
      encoder: resnet18
      augment: dissertation
      data: synthetic
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: egofusion
      hydra/sweeper: basic
      hydra/launcher: basic
      hydra/output: default
  verbose: false
