"""Every follower of OpenACC part10, part8, part2 and part12 fitted with davis (alpha, k, h) and linear_acc (k1, k2,
eta, h) on its longest gap-free stretch of at least 60 s, with no --set, against the independent fit of
tests/independent_fit.py; writes docs/real-acc-fits.md. Needs the openacc_zalazone dataset in the data directory
(accplat data fetch openacc_zalazone, or ACCPLAT_DATA).

    .venv/bin/python docs/real_acc_fits.py [RESULTS_DIR]
"""

import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

import independent_fit  # noqa: E402
from accplat import api, data, traces  # noqa: E402

FILES = ("short_setting__dynamic_part10.csv", "medium_setting__dynamic_part8.csv", "long_setting__dynamic_part2.csv",
         "short_setting__dynamic_part12.csv")
LAWS = (("davis", "alpha,k,h"), ("linear_acc", "k1,k2,eta,h"))
MIN_SECONDS = 60.0


def rows(results: Path):
    for name in FILES:
        path = data.resolve(f"openacc_zalazone/{name}")
        tr = traces.read(path)
        gap = tr.following_gap(5.0)
        for v in tr.vehicles:
            if tr.fittable(v.number):
                continue
            c = tr.index(v.number)
            found = traces.stretches(tr, [c], gap, MIN_SECONDS)
            if not found:
                yield dict(file=name, car=v.number, label=v.label, law="-", note="no gap-free stretch of 60 s")
                continue
            st = max(found, key=lambda s: s.seconds(tr))
            t0, t1 = float(tr.time[st.first]), float(tr.time[st.last])
            for law, fit in LAWS:
                start = time.perf_counter()
                r = api.calibrate(str(path), law=law, fit=fit, follower=v.number, span=f"{t0!r}:{t1!r}",
                                  results_dir=results, record=False).report
                took = time.perf_counter() - start
                lim = {n: r["limits_raised"][n]["fit"] if n in r["limits_raised"] else 1.0 for n in ("a_max", "b_max")}
                sl = slice(st.first, st.last + 1)
                _, rmse = independent_fit.fit(law, {n: tuple(b) for n, b in r["bounds"].items()}, tr.time[sl],
                                              tr.speed[sl, tr.ahead_index(c)], gap[sl, c], tr.speed[sl, c],
                                              lim["a_max"], lim["b_max"])
                yield dict(file=name, car=v.number, label=v.label, law=law, t0=t0, t1=t1, report=r, independent=rmse,
                           seconds=took)


def fmt(row) -> str:
    setting = row["file"].split("_")[0][0].upper()
    part = row["file"].rsplit("_", 1)[-1].removesuffix(".csv")
    if row["law"] == "-":
        return f"| {part} | {setting} | {row['car']} {row['label']} | - | {row['note']} | | | | | |"
    r = row["report"]
    params = ", ".join(f"{n} {r['parameters'][n]:.3g}" + ("*" if n in r["at_bounds"] else "") for n in
                       independent_fit.ORDER[row["law"]])
    verdict = {True: "stable", False: "UNSTABLE", "undetermined": "undetermined"}[r["string_stable"]]
    peak = max(s["peak_gain"] for s in r["string_speeds"])
    conf = "; ".join("/".join(p) for p in r["confounded"]) or "-"
    return (f"| {part} | {setting} | {row['car']} {row['label']} | {row['law']} | {row['t1'] - row['t0']:.0f} | "
            f"{params} | {r['rmse_gap']:.3f} ({row['independent']:.3f}) | {verdict} ({r['string_agreement']:.0%}, "
            f"peak {peak:.3f}) | {conf} | {', '.join(sorted(r['limits_raised'])) or '-'} |")


def main():
    results = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="real-acc-fits-"))
    lines = []
    for row in rows(results):
        lines.append(fmt(row))
        print(lines[-1], flush=True)
    head = ("| part | setting | car | law | stretch s | parameters (* at a bound) | gap RMSE m (independent) | "
            "verdict (agreement, peak gain) | confounded | limits raised |\n|---|---|---|---|---|---|---|---|---|---|")
    out = HERE / "real-acc-fits.md"
    text = out.read_text() if out.exists() else ""
    marker_a, marker_b = "<!-- table: docs/real_acc_fits.py -->", "<!-- end table -->"
    table = f"{marker_a}\n{head}\n" + "\n".join(lines) + f"\n{marker_b}"
    if marker_a in text and marker_b in text:
        text = text[:text.index(marker_a)] + table + text[text.index(marker_b) + len(marker_b):]
    else:
        text = text + "\n" + table + "\n"
    out.write_text(text)
    print(f"-> {out}")


if __name__ == "__main__":
    main()
