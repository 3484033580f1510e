# Multi-GPU and multi-node DDP (Lightning's "ddp" strategy): one process per GPU, gradients
# averaged over NCCL after every step, BatchNorm statistics synchronised across processes.
#   one machine:  python train.py trainer=ddp trainer.devices=4
#   SLURM:        python train.py -m hydra/launcher=submitit_slurm trainer=ddp \
#                   trainer.devices=4 trainer.num_nodes=2   (docs/SCALING.md)
# data.batch_size is per process, as everywhere in Lightning: the global batch is
# data.batch_size * devices * num_nodes.
# On one machine, Lightning starts ranks 1.. by re-running `python train.py` with the same
# overrides into the same run folder; that works for single runs. For multiruns and sweeps on
# one machine use trainer.strategy=ddp_spawn (as trainer=ddp_cpu does); under SLURM, srun
# starts the processes and plain ddp is right.
defaults:
  - gpu
  - _self_

strategy: ddp
# GPUs per node (an integer for the submitit launchers: one SLURM task per GPU), and nodes.
devices: auto
num_nodes: 1
sync_batchnorm: true
precision: bf16-mixed
