# linecal on a Slurm cluster, through snakemake-executor-plugin-slurm:
#
#   snakemake --profile profiles/slurm            # from the login node, in the repo
#
# Each non-local job becomes one `sbatch` job (one Slurm job per session per
# rule); Snakemake itself stays on the login node and polls the queue.
# The workflow profile profiles/default is applied too (Snakemake 9 does that
# by itself) and overrides this file on the keys both set: keep them disjoint.
# See docs/cluster.md.

executor: slurm

# Slurm jobs in flight at once (queued or running).
jobs: 50

# Job status: `squeue` (it lists finished jobs for MinJobAge seconds, 300 by
# default). REQUIRED on clusters without slurmdbd (AccountingStorageType=
# accounting_storage/none, such as ci/slurm-up.sh's test cluster): there the
# default `sacct` never reports a job as finished and Snakemake waits forever
# (even SIGTERM does not stop it). With slurmdbd, `sacct` is the more robust
# choice: delete this line.
slurm-status-command: squeue

# First status check this many seconds after a submission, and again after
# each check that saw a job finish (+10 s per check that saw none, up to 180 s).
# The plugin's default is 40 s; 10 s shortens short pipelines by tens of
# seconds per rule level at the cost of one squeue call per 10 s. Keep it
# <= MinJobAge / 3, or squeue may miss jobs that finished in between.
slurm-init-seconds-before-status-checks: 10

# Submit without --account: the test cluster has no accounts. On a cluster that
# requires one, delete this line and set `slurm_account` in default-resources
# below (or run `snakemake --profile profiles/slurm --default-resources
# slurm_account=myproj ...`); without either, the plugin guesses one from
# sacctmgr / sshare.
slurm-no-account: true

# Resources of every rule that does not set its own (rules/*.smk `resources:`
# override these per rule). mem_mb is per job (sbatch --mem), runtime in
# minutes (sbatch --time; Slurm kills the job when it runs out).
default-resources:
  - mem_mb=1000
  - runtime=15
  - cpus_per_task=1
  # A real cluster typically also needs (uncomment and fill in):
  # - slurm_account=myproject      # sbatch --account  (remove slurm-no-account above)
  # - slurm_partition=short        # sbatch --partition (default: the cluster's default partition)

# Shared file system: wait this long for a job's outputs to appear on the
# submitting node (NFS attribute caching) before declaring them missing.
latency-wait: 30

# Retry a failed job once (a node failure, a preempted job); each retry is a
# new Slurm job.
retries: 1
