"""``model identify`` end to end: logs in, the identified vehicle file (and report) out."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from tiltquad_px4.errors import UserError
from tiltquad_px4.formatting import text_table
from tiltquad_px4.identify.data import identification_data
from tiltquad_px4.identify.estimate import Identification, identify
from tiltquad_px4.identify.vehicle_out import identified_toml, identified_vehicle
from tiltquad_px4.model.vehicle import Vehicle, load_vehicle

__all__ = ["identify_logs", "summary_table"]


def _say(progress: bool, text: str) -> None:
    if progress:
        print(text, file=sys.stderr, flush=True)


def identify_logs(logs: list[str], base: Vehicle, out: str | Path,
                  report_dir: str | Path | None = None, progress: bool = True
                  ) -> Identification:
    """Identify ``base`` from ``logs``, write the vehicle TOML ``out`` (checked by loading it
    back) and, with ``report_dir``, ``identification.json`` and PNG plots there."""
    datas = []
    for path in logs:
        _say(progress, f"reading {path}")
        datas.append(identification_data(path, base))
    _say(progress, "fitting lags, thrust map, effectiveness and inertia")
    ident = identify(datas, base)
    for n in ident.notes:
        _say(progress, f"note: {n}")
    v = ident.values
    vehicle = identified_vehicle(base, v["KT"].value, v["KQ"].value,
                                 np.array([v[k].value for k in ("Ixx", "Iyy", "Izz")]),
                                 v["motor time constant"].value,
                                 v["servo time constant"].value if base.servos else None)
    dead = v["dead time"]
    notes = [n for d in datas for n in d.notes]
    for n in notes:
        _say(progress, f"note: {n}")
    header = [*notes, *ident.notes, "dead time (command to IMU, not a vehicle-file value): "
              f"{dead.value * 1e3:.2f} ms, 95 % {dead.lo * 1e3:.2f} .. {dead.hi * 1e3:.2f} ms",
              "fit quality (VAF %):",
              *[f"  {k}: {x:.1f}" for k, x in ident.vaf.items()]]
    text = identified_toml(vehicle, v, ident.logs, base.name, header)
    out = Path(out)
    try:
        out.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UserError(f"{out}: cannot write the vehicle file: {exc.strerror}") from None
    load_vehicle(out)
    if report_dir is not None:
        from tiltquad_px4.identify.report import write_report

        write_report(ident, base, Path(report_dir))
    return ident


def summary_table(ident: Identification, base: Vehicle) -> str:
    """The identified values against the base vehicle's, with their 95 % intervals."""
    base_vals = {"KT": base.rotors[0].propeller.kt, "KQ": base.rotors[0].propeller.kq,
                 "Ixx": base.inertia[0, 0], "Iyy": base.inertia[1, 1],
                 "Izz": base.inertia[2, 2],
                 "motor time constant": base.rotors[0].motor.time_constant,
                 "servo time constant": base.servos[0].time_constant if base.servos else None,
                 "dead time": None}
    rows = []
    for k, e in ident.values.items():
        b = base_vals.get(k)
        rows.append([k, f"{e.value:.5g}", f"{e.lo:.5g} .. {e.hi:.5g}", e.unit,
                     "-" if b is None else f"{b:.5g}",
                     "-" if not b else f"{100 * (e.value / b - 1):+.1f} %"])
    table = text_table(["quantity", "estimate", "95 % interval", "unit", base.name,
                        "change"], rows, align="lrrlrr")
    vaf = ", ".join(f"{k} {x:.1f}" for k, x in ident.vaf.items())
    return f"{table}\nfit quality (VAF %): {vaf}"


def to_json(ident: Identification) -> str:
    """The report's JSON text."""
    return json.dumps(ident.to_dict(), indent=2) + "\n"
