# @package _global_
# Precision study (issue 15): float32 against bf16 autocast (AMX / AVX-512 BF16 on CPU), same
# data, same epochs, same seeds; the accuracy half of the bf16 decision (the speed half is
# `egofusion-bench`, bf16_over_fp32_cpu_preset).
#   python train.py +study=precision
#   egofusion-report outputs/multirun/<date>/<time>
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      trainer.precision: 32-true,bf16-mixed
      # Every configuration over 3 seeds (overridable: seed=1 or seed=1,2,3,4,5).
      seed: 1,2,3
