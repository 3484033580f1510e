# SLURM through Hydra's submitit launcher, with egofusion's defaults:
#   python train.py -m hydra/launcher=slurm hydra.launcher.partition=gpu \
#     trainer=ddp trainer.devices=4 seed=1,2,3
# submits the multirun's jobs as one SLURM job array and waits for them (docs/SCALING.md).
# It is the hydra-submitit-launcher package's own `submitit_slurm` (first default below), so
# every key of the package is here, typed: qos, account, constraint, gres, mem_per_gpu,
# additional_parameters, setup (lines before srun), array_parallelism, max_num_timeout, ...
# Only the values below differ. (A file named submitit_slurm.yaml would hide the package's
# config of that name, or be merged onto it by Hydra's deprecated automatic schema matching.)
defaults:
  - submitit_slurm
  - _self_

# sbatch --partition (null: the cluster's default).
partition: null
# sbatch --time, in minutes.
timeout_min: 240
# sbatch --cpus-per-task: the cores of one task (one DDP rank); threads=auto uses them all.
cpus_per_task: 8
# sbatch --mem, in GB per node (null: the partition's default).
mem_gb: null
# DDP inside a job: one task per device. srun starts the tasks and Lightning's SLURMEnvironment
# reads their ranks (SLURM_NTASKS, SLURM_PROCID, SLURM_LOCALID, SLURM_NODEID); it stops with a
# hint if SLURM_NTASKS_PER_NODE differs from trainer.devices or SLURM_NNODES from
# trainer.num_nodes, so both follow the trainer here.
tasks_per_node: ${egofusion.devices:${oc.select:trainer.devices,1}}
nodes: ${oc.select:trainer.num_nodes,1}
# sbatch --gpus-per-node: trainer.devices on GPU trainers (trainer=gpu|ddp), none on CPU ones.
gpus_per_node: ${egofusion.gpus:${trainer.accelerator},${oc.select:trainer.devices,1}}
