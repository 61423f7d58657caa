# linecal: calibrate line-scan cameras with a two-axis pan-tilt turntable and a
# striped board (Zhou et al. 2017, DOI 10.11834/jig.170066), and check the
# result against a generalised fit.
#
#   data/<session path>/              one session: session.yaml captures.png turntable.vnl
#   data/synthetic/<lens>/sNN/        the built-in synthetic sessions (rule simulate)
#   results/
#     sessions/<session path>/
#       edges.vnl                     one row per board edge: u_i, theta_i (both variants)
#       observations.vnl.gz           one row per edge per capture (gzip vnlog)
#       paper.yaml                    the paper's model solved, with its iteration history
#       mrcal.yaml                    the generalised mrcal line-projection fit, with sigmas
#       residuals.vnl.gz              the fit's residual of every observation (gzip vnlog)
#       calibration.yaml              the per-session result of record: both methods and
#                                     the recommended one (either method may fail alone)
#       camera.cameramodel            the recommended result as an mrcal camera model
#                                     (imagersize (N, 1))
#       certificate.html              the result at a glance, k = 2 uncertainties
#       intrinsics_covariance.json    the fit's full covariance (for the hand-over)
#       handover/                     pixel_to_angle.vnl resample_lut.vnl opencv.yaml
#                                     covariance.json (one job, every session)
#     mounts/<mount id>/
#       calibration.yaml              the joint fit of the sessions sharing mount.id: one
#                                     set of intrinsics and one projection-centre offset
#       camera.cameramodel            that joint fit as an mrcal camera model
#       certificate.html              its calibration certificate
#     tables/
#       table1..table5.{csv,md}       the paper's Tables 1-5
#       crosscheck.{csv,md}           paper minus mrcal per session, verdicts
#       mounts.{csv,md}               one row per mount (when some session has a mount)
#       accuracy_vs_truth.{csv,md}    synthetic sessions: error of every parameter
#       failed_sessions.{csv,md}      sessions that failed: file, problem, fix
#     figures/...                     per session PNGs (every run, one job per lens folder)
#                                     and per lens PNGs (also in the report)
#     drift/<lens label>/             history.png diff.png drift.json (one job, every label)
#     report.html                     `make report` (snakemake --report results/report.html)
#     audit/audit.{md,csv}            `make audit`: every result checked against its inputs
#     logs/<stage>/...                one log per stage of a session, per job otherwise
#     benchmarks/accuracy/...         `snakemake benchmark_accuracy`: three methods vs truth and
#                                     the Cramer-Rao bound (summary.csv, targets.md, accuracy.png)
#     benchmarks/speed/...            `snakemake benchmark_speed`: stage times, edge throughput,
#                                     fit time, wall time and memory (summary.md, speed.png)
#     benchmarks/rules/<rule>/...     every job's time and memory (its output timing)


from snakemake.utils import min_version

min_version("9.0")


configfile: "config/config.yaml"


report: "report/workflow.rst"


include: "rules/common.smk"
include: "rules/report_helpers.smk"
include: "rules/simulate.smk"


# a session's stages: one job per session (config session_jobs: one) or one per stage
if ONE_JOB:

    include: "rules/session.smk"

else:

    include: "rules/stages.smk"


include: "rules/mounts.smk"
include: "rules/handover.smk"
include: "rules/report.smk"
include: "rules/tables.smk"
include: "rules/audit.smk"
include: "rules/bench_accuracy.smk"
include: "rules/bench_speed.smk"
include: "rules/docs.smk"


onstart:
    # one run at a time per results folder, whichever work folder it runs from
    # (Snakemake's own lock is per work folder): held until this process ends
    hold_results_lock()
    # no scheduling round every second (a local run at Snakemake's default rate limit)
    local_rate_limit()
    # the local jobs of rule session and the figures forked from one warm process
    start_warm_server()


onerror:
    stop_warm_server()
    after_run("error")


onsuccess:
    stop_warm_server()
    after_run("success")


rule all:
    default_target: True
    input:
        final_outputs(),
        of_selected(report_files()),
