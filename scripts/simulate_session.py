"""Write one synthetic session of the built-in rig (session data contract, format 1).

    python scripts/simulate_session.py --config config/config.yaml --lens 06mm --index 1 \
        --out data/synthetic/06mm/s01

Writes session.yaml, captures.png, turntable.vnl and truth.yaml into --out; the
same config, lens and index always give byte-identical files.
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from linecal import session, simulate
from linecal.workflow import stage


def run(simulation: dict, lens_key: str, index: int, out_dir: str | Path, log_path=None):
    log = stage.start("simulate", log_path)
    spec, seeds = simulate.session_spec(simulation, lens_key, index)
    log.info("simulating %s session %s into %s", lens_key, spec["session_id"], out_dir)
    sim = simulate.simulate_session(spec, seeds, progress=log.info)
    counts = {
        int(s): int((sim.turntable["stripe"] == s).sum()) for s in set(sim.turntable["stripe"])
    }
    log.info(
        "%d captures x %d px, %d stripes (%s captures each)",
        *sim.image.shape,
        len(counts),
        sorted(set(counts.values())),
    )
    paths = session.write_session(out_dir, sim.meta, sim.image, sim.turntable, sim.truth)
    for p in paths:
        log.info("wrote %s (%d bytes)", p, p.stat().st_size)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True, help="workflow config YAML (validated)")
    p.add_argument("--lens", required=True, help="key of simulation.catalog, e.g. 06mm")
    p.add_argument("--index", type=int, required=True, help="session number, 1-based")
    p.add_argument("--out", required=True, help="session directory to write")
    a = p.parse_args(argv)
    from linecal import config as cfgmod

    cfg = cfgmod.load_config(a.config)
    return stage.main_guard(lambda: run(cfg["simulation"], a.lens, a.index, a.out), "simulate")


def snakemake_main(sm) -> int:
    return stage.main_guard(
        lambda: run(
            sm.params.simulation,
            sm.params.lens,
            int(sm.params.index),
            Path(sm.output.session_yaml).parent,
            stage.snakemake_log(sm),
        ),
        "simulate",
    )


if __name__ == "__main__":
    sys.exit(snakemake_main(snakemake) if "snakemake" in globals() else main())  # noqa: F821
