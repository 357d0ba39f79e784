# Sweeps on a SLURM cluster (pip install -e ".[slurm]"); set partition and account
# for your cluster, e.g. hydra.launcher.partition=gpu hydra.launcher.account=myproj
_target_: hydra_plugins.hydra_submitit_launcher.submitit_launcher.SlurmLauncher
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
timeout_min: 120
cpus_per_task: 4
gpus_per_node: 0
tasks_per_node: 1
mem_gb: 16
nodes: 1
name: ${hydra.job.name}
partition: null
qos: null
comment: null
constraint: null
exclude: null
gres: null
cpus_per_gpu: null
gpus_per_task: null
mem_per_gpu: null
mem_per_cpu: null
account: null
signal_delay_s: 120
max_num_timeout: 0
additional_parameters: {}
array_parallelism: 256
setup: null
