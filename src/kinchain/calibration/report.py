"""Calibration reports: human text (mm and degrees for reading) and JSON-ready dicts (SI units),
and an optional figure (matplotlib, the ``plot`` extra)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from kinchain._jsonout import json_ready as _clean

if TYPE_CHECKING:
    from kinchain.calibration.result import CalibrationResult, ErrorStats
from kinchain.lie.so3 import _log as _log3

__all__ = ["report_dict", "text_report"]

_DEG = 180.0 / math.pi


def _fmt_stats(label: str, s: ErrorStats | None) -> str:
    if s is None:
        return f"  {label:<18} -"
    line = f"  {label:<18} {s.pos_mean * 1e3:9.4f} {s.pos_rms * 1e3:9.4f} {s.pos_max * 1e3:9.4f}"
    if s.rot_mean is not None:
        assert s.rot_rms is not None and s.rot_max is not None
        line += f"   {s.rot_mean * _DEG:9.5f} {s.rot_rms * _DEG:9.5f} {s.rot_max * _DEG:9.5f}"
    return line


def _display(value: float, unit: str) -> tuple[float, str]:
    if unit == "rad/Nm":
        return value * 1e3, "mrad/Nm"
    if unit == "1":
        return value, ""
    return (value * 1e3, "mm") if unit == "m" else (value * _DEG, "deg")


def text_report(
    res: CalibrationResult,
    *,
    source: str = "",
    n_fit: int | None = None,
    n_holdout: int = 0,
    sigma: tuple[float, float | None] | None = None,
    unused: tuple[str, ...] = (),
    units: dict[str, str] | None = None,
) -> str:
    """A plain-text report of a calibration (lengths in mm, angles in degrees)."""
    m = res.nominal
    idf = res.identifiability
    L: list[str] = []
    hay = (
        f"Hayati β on rows {', '.join(map(str, m.hayati_rows))}"
        if m.hayati_rows
        else "no Hayati rows"
    )
    L.append(f"kinchain calibration of {m.name!r}: {m.dof} joints, modified DH ({hay})")
    kinds = list(getattr(res, "kinds", ["pose"]))
    if kinds in (["pose"], ["position"]):
        kind = "full pose (r = 6)" if idf.r == 6 else "position only (r = 3)"
        what = "poses"
    else:
        kind = ", ".join(kinds)
        what = "rows"
    L.append(
        f"measurements: {source or '-'}: "
        f"{n_fit if n_fit is not None else idf.n_poses} {what} fitted, "
        f"{n_holdout} held out; {kind}"
    )
    if sigma is not None:
        sp, sr = sigma
        s = f"stated noise: σ_pos = {sp * 1e3:.4g} mm"
        if sr is not None and idf.r == 6:
            s += f", σ_rot = {sr * _DEG:.4g} deg"
        L.append(s)
    if unused:
        L.append(f"columns not used: {', '.join(unused)}")
    if units:
        L.append("read as: " + ", ".join(f"{c} {u}" for c, u in units.items()))
    reg = res.registration
    if reg is not None:
        p = reg.base[:3, 3]
        ang = math.degrees(float(np.linalg.norm(_log3(reg.base[:3, :3]))))
        L.append(
            f"measurement frame (closed-form registration, {reg.method}): frame {{0}} of the robot at "
            f"[{p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}] m, rotated {ang:.3f} deg; residual pos RMS "
            f"{reg.pos_rms * 1e3:.4g} mm"
            + (f", rot RMS {reg.rot_rms * _DEG:.4g} deg" if reg.rot_rms is not None else "")
        )
    L.append(f"level: {res.level}" + (f", prior ({len(res.prior)} joint parameters)" if res.prior else ""))
    if res.cross_validation is not None:
        L.append("")
        L.append(res.cross_validation.summary().rstrip("\n"))
    L.append("")
    L.append("Identifiability (at the model the last stage started from, fitting poses, columns scaled to unit norm)")
    L.append(
        f"  {len(idf.names)} parameters, {len(idf.fixed_by_user)} fixed by you, "
        f"{len(idf.fixed_by_model)} held by the Hayati convention, "
        f"{idf.n_identifiable} identifiable (rank {idf.rank})"
    )
    O = idf.indices
    L.append(
        f"  condition number {idf.condition_number:.4g}; O1 = {O['O1']:.4g}, O2 = {O['O2']:.4g}, "
        f"O3 = {O['O3']:.4g}, O4 = {O['O4']:.4g}, O5 = {O['O5']:.4g}"
    )
    if idf.fixed_by_user:
        L.append(f"  fixed by you: {', '.join(idf.fixed_by_user)}")
    for k, why in idf.fixed_by_model.items():
        L.append(f"  {k}: {why}")
    if idf.unidentifiable:
        L.append(
            "  not identifiable from these poses (held at nominal; the kept ones absorb them):"
        )
        w = max(len(k) for k in idf.unidentifiable)
        for k, why in idf.unidentifiable.items():
            L.append(f"    {k:<{w}}  {why}")
    for wmsg in idf.warnings:
        L.append(f"  warning: {wmsg}")
    ref = res.identifiability_refined
    if ref is not None:
        more = [k for k in ref.identifiable if k not in idf.identifiable]
        L.append(
            f"  at the calibrated model {ref.n_identifiable} are identifiable "
            f"(condition number {ref.condition_number:.4g}): the nominal's special geometry hid "
            f"{', '.join(more)}; they were estimated in a second pass"
        )
    L.append("")
    name = "Levenberg-Marquardt" if res.method == "lm" else "Gauss-Newton"
    L.append(f"Iterations ({name}, loss {res.loss})")
    L.append("     k          cost   pos RMS [mm]  rot RMS [deg]        step    damping")
    for h in res.history:
        rot = f"{h.rot_rms * _DEG:14.6f}" if h.rot_rms is not None else f"{'-':>14}"
        mark = "" if h.accepted else "  (rejected)"
        L.append(
            f"  {h.iteration:4d} {h.cost:13.6g} {h.pos_rms * 1e3:14.6f}{rot} "
            f"{h.step:11.3g} {h.damping:10.3g}{mark}"
        )
    sh = (
        f"σ̂ = {res.sigma_hat:.4g} (≈ 1 when the stated noise fits)"
        if res.sigma_hat is not None
        else "σ̂ unavailable (no more equations than parameters)"
    )
    L.append(
        f"  {'converged' if res.converged else 'NOT converged'}: {res.reason} "
        f"({res.iterations} iterations); {sh}"
    )
    if res.stages:
        L.append(
            "  stages: "
            + "; ".join(
                f"{st['level']} ({st['n_estimated']} parameters, {st['iterations']} iterations, "
                f"pos RMS {st['fit_pos_rms'] * 1e3:.4g} mm)"
                for st in res.stages
            )
        )
    L.append("")
    L.append("Parameters (estimated ones; change ± standard error)")
    L.append(
        f"  {'name':<10} {'nominal':>14} {'estimate':>14} {'change':>12} {'± stderr':>11}  unit"
    )
    for p in res.parameters:
        if p["status"] != "estimated":
            continue
        nan = float("nan")
        nom, unit = _display(nan if p["nominal"] is None else p["nominal"], p["unit"])
        est, _ = _display(nan if p["estimate"] is None else p["estimate"], p["unit"])
        ch, _ = _display(nan if p["change"] is None else p["change"], p["unit"])
        se, _ = _display(p["stderr"] if p["stderr"] is not None else float("nan"), p["unit"])
        L.append(f"  {p['name']:<10} {nom:14.6f} {est:14.6f} {ch:+12.6f} {se:11.3g}  {unit}")
    L.append("  (base.* and tool.* are corrections T ← T exp([ξ]) in the frame itself)")
    defl = getattr(res, "deflections", None)
    if defl:
        terms = res.joint_terms
        L.append("")
        L.append(
            "Joint terms beyond geometry: q_eff = q + c τ(q) + b tanh(τ/τ₀), τ the gravity torque of the robot's "
            f"inertials (τ₀ = {terms.smoothing:g} N m)"
        )
        L.append(f"  {'term':<14} {'value':>12} {'± stderr':>10}  unit      largest deflection over the poses")
        rows = {p["name"]: p for p in res.parameters}
        for kk, nm in enumerate(terms.names):
            row = rows[nm]
            v, unit = _display(float(terms.values[kk]), row["unit"])
            s_, _ = _display(row["stderr"] if row["stderr"] is not None else float("nan"), row["unit"])
            d = defl[nm]
            L.append(
                f"  {nm:<14} {v:12.5g} {s_:10.3g}  {unit:<8}  {d['max_deflection'] * 1e3:.3g} mrad, "
                f"{d['max_tool_displacement'] * 1e3:.3g} mm at the tool"
            )

    extras = getattr(res, "extras", {})
    if extras:
        L.append("")
        L.append("Estimated by the measurement types (m; markers in the tool frame, planes and points in the "
                 "measurement frame)")
        for key, v in extras.items():
            if isinstance(v, dict):
                txt = ", ".join(f"{k2} {_num_list(x)}" for k2, x in v.items())
            else:
                txt = _num_list(v)
            L.append(f"  {key:<16} {txt}")
    if res.selection:
        L.append("")
        L.append("Held by parameter selection (not resolved by these poses):")
        for nm, why in res.selection.items():
            L.append(f"  {nm}: {why}")
    if res.prior:
        L.append("")
        L.append(
            "Prior (MAP): standard deviations of the joint parameters about nominal: "
            + ", ".join(
                f"{g} {v * 1e3:.3g} mm" if g in ("length", "offset_prismatic") else f"{g} {math.degrees(v):.3g} deg"
                for g, v in _prior_groups(res).items()
            )
        )
    pred = res.predicted
    if pred:
        L.append("")
        pv = {k: float("nan") if x is None else float(x) for k, x in pred.items()}
        rot = ""
        if pred.get("fit_rot_rms") is not None:
            rot = (
                f"; rotation RMS {math.degrees(pv['fit_rot_rms']):.4g} deg / "
                f"{math.degrees(pv['range_rot_rms']):.4g} deg"
            )
        L.append(
            "Predicted model error (the estimate's covariance propagated, without measurement noise): "
            f"position RMS {pv['fit_pos_rms'] * 1e3:.4g} mm over the fitting poses, "
            f"{pv['range_pos_rms'] * 1e3:.4g} mm over the joint ranges{rot}"
        )
    L.append("")
    fin = res.identifiability_refined or idf
    L.append(
        "Encoder offsets (change of θ, rad → deg, of revolute joints; of d, m → mm, of prismatic)"
    )
    for i, (jn, v) in enumerate(res.encoder_offsets.items()):
        revolute = m.joint_types[i] == "revolute"
        key = f"theta{i + 1}" if revolute else f"d{i + 1}"
        val, unit = (v * _DEG, "deg") if revolute else (v * 1e3, "mm")
        note = ""
        if key in fin.unidentifiable:
            note = "  (not identifiable: " + fin.unidentifiable[key] + ")"
        elif key in fin.fixed_by_user:
            note = "  (fixed by you)"
        elif key in fin.fixed_by_model:
            note = "  (held: Hayati row)"
        L.append(f"  {jn:<16} {val:+12.6f} {unit}{note}")
    L.append("")
    rot_hdr = "   rot mean   rot RMS   rot max [deg]" if idf.r == 6 else ""
    L.append(f"Errors              pos mean   pos RMS   pos max [mm]{rot_hdr}")
    L.append(_fmt_stats("fit, before", res.fit_before) + ("  (nominal, registered)" if res.registration else ""))
    L.append(_fmt_stats("fit, after", res.fit_after))
    if res.fit_after_inliers is not None:
        L.append(_fmt_stats("  w/o outliers", res.fit_after_inliers))
    errors = getattr(res, "errors", {})
    if len(errors) > 1 or (errors and kinds not in (["pose"], ["position"])):
        for kd, v in errors.items():
            ho = (
                f"; held out {v['holdout_before'] * 1e3:.4f} -> {v['holdout_after'] * 1e3:.4f} mm"
                if "holdout_after" in v
                else ""
            )
            L.append(f"  {kd}: RMS {v['before'] * 1e3:.4f} -> {v['after'] * 1e3:.4f} mm{ho}")
    if res.holdout_before is not None:
        L.append(_fmt_stats("held out, before", res.holdout_before))
        L.append(_fmt_stats("held out, after", res.holdout_after))
        if res.holdout_after_inliers is not None:
            L.append(_fmt_stats("  w/o outliers", res.holdout_after_inliers))
    if sigma is not None:
        sp, sr = sigma
        floor = (
            "  noise floor: a perfect model shows position RMS √3 σ_pos = "
            f"{math.sqrt(3) * sp * 1e3:.4g} mm"
        )
        if sr is not None and idf.r == 6:
            floor += f", rotation RMS √3 σ_rot = {math.sqrt(3) * sr * _DEG:.4g} deg"
        L.append(floor)
    if res.warnings:
        L.append("")
        for wmsg in res.warnings:
            if wmsg not in idf.warnings:
                L.append(f"warning: {wmsg}")
    if res.outliers:
        shown = ", ".join(map(str, res.outliers[:20])) + (" …" if len(res.outliers) > 20 else "")
        L.append("")
        L.append(
            f"Suspected outliers ({len(res.outliers)} poses far beyond the others), "
            f"at lines: {shown}"
        )
        if res.loss == "linear":
            L.append("  they pull a least-squares fit; consider --loss cauchy or removing them")
    if res.holdout_outliers:
        shown = ", ".join(map(str, res.holdout_outliers[:20]))
        L.append(
            f"Held-out poses that the calibrated model misses as badly "
            f"({len(res.holdout_outliers)}), at lines: {shown}"
        )
    return "\n".join(L) + "\n"


def _num_list(v: Any) -> str:
    """A value or a list of values, 6 significant digits."""
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(f"{float(x):.6g}" for x in v) + "]"
    return f"{float(v):.6g}"


def _prior_groups(res: CalibrationResult) -> dict[str, float]:
    from kinchain.calibration.priors import parameter_group

    out: dict[str, float] = {}
    for nm, v in (res.prior or {}).items():
        g = parameter_group(res.nominal, nm)
        if g is not None:
            out.setdefault(g, v)
    return out


def report_dict(
    res: CalibrationResult, *, source: str = "", output: str | None = None, n_holdout: int = 0
) -> dict[str, Any]:
    """A JSON-ready report (SI units)."""
    d = res.to_dict()
    d["robot"] = res.nominal.name
    d["measurements"] = source
    d["n_holdout"] = n_holdout
    d["output"] = output
    d["units"] = "m, rad"
    return _clean(d)
