"""Opens a recording in rerun's real viewer (headless, software renderer)
exactly as the README says, and checks what a user would see.

usage: check_rerun_viewer.py RECORDING.rrd BLUEPRINT.rbl SHOT_DIR VMAX [--open] [--lanes R] [--lights]

The .rrd is what `rerun mcap convert --timeline-type duration
--application-id tca` made of a default `tca run --out` recording; the
viewer is started as `rerun BLUEPRINT.rbl RECORDING.rrd` (plus the flags
that make it headless), blueprint first as the README says. Checks:
* no view reports an error, and the step axis is a duration timeline;
* a 3D view shows /tca/ring, named "ring ..." (with --open "road ..."),
  a 2D view /tca/spacetime, time-series views
  /tca/metrics (two: density and flow, and the mean speed on its own axis);
* the screenshot of the ring view holds points in several speed colours
  (the recorder's colours: red for stopped, viridis by v / vmax), spread
  around the ring (with --open: along the road, left and right of its
  middle); the space-time view shows both road and vehicles;
* with --lanes R, the coloured points lie on R concentric circles (road
  lane l at radius 100 - 8 l scene units): the radii of the coloured
  pixels around the picture's centre fall into R separate bands; with
  --open and --lanes R, on R parallel lines (road lane l at y = 8 l scene
  units): the coloured pixels' offsets across the road's direction fall
  into R separate bands;
* with --lights (the brake-light model), lit brake lights show as magenta
  rear points.
Screenshots of the whole viewer and of each view are kept in SHOT_DIR.
"""

import io
import math
import os
import sys
import time

import rerun as rr
from PIL import Image

from common import check, fail

STOPPED = (230, 25, 25)
BRAKE = (255, 0, 220)
VIRIDIS = [(68, 1, 84), (71, 44, 122), (59, 82, 139), (44, 114, 142), (33, 145, 140),
           (39, 173, 129), (92, 200, 99), (170, 220, 50), (253, 231, 37)]
PORT = 9877


def speed_colour(v, vmax):
    """The colour the recorder gives speed v (see crates/tca-record)."""
    if v == 0:
        return STOPPED
    f = min(v / max(vmax, 1), 1.0) * 8
    i = min(int(f), 7)
    t = f - i
    return tuple(round(a + t * (b - a)) for a, b in zip(VIRIDIS[i], VIRIDIS[i + 1]))


def wait_loaded(viewer, seconds=60):
    deadline = time.monotonic() + seconds
    s = None
    while time.monotonic() < deadline:
        try:
            s = viewer.get_state()
        except Exception:  # the viewer's control server is still starting
            time.sleep(0.5)
            continue
        recs = [r for r in s.recordings if r.timelines]
        # The default layout shows up first; the blueprint replaces it
        # once loaded (a 3D view on / is the default's, not ours).
        ours = s.views and all(v.origin != "/" for v in s.views)
        if recs and not s.loading and ours:
            return s
        time.sleep(0.5)
    fail(f"the viewer did not load the recording with the blueprint: views {[(v.view_class, v.origin) for v in s.views] if s else 'none'}")


def shot(viewer, view_id, path):
    png = viewer.take_screenshot(view_id)
    with open(path, "wb") as f:
        f.write(png)
    return Image.open(io.BytesIO(png)).convert("RGB")


def near(p, c, tol=14):
    return all(abs(a - b) <= tol for a, b in zip(p, c))


def main():
    rrd, rbl, shots, vmax = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
    open_road = "--open" in sys.argv[5:]
    lanes = int(sys.argv[sys.argv.index("--lanes") + 1]) if "--lanes" in sys.argv else 1
    lights = "--lights" in sys.argv[5:]
    os.makedirs(shots, exist_ok=True)
    viewer = rr.Viewer.spawn(headless=True, port=PORT, hide_welcome_screen=True,
                             extra_args=[os.path.abspath(rbl), os.path.abspath(rrd)])
    try:
        s = wait_loaded(viewer)
        rec = next(r for r in s.recordings if r.store_id == s.active_recording)
        log_time = next(t for t in rec.timelines if t.name == "message_log_time")
        check(log_time.time_type == "duration", f"message_log_time is {log_time.time_type}, not a duration")
        # Step t is t seconds after step 0.
        check(log_time.start == 0 and log_time.end % 10**9 == 0 and log_time.end > 0,
              f"message_log_time spans {log_time.start}..{log_time.end} ns, not whole steps from 0")
        # Pause at the last step, so every view shows the same moment.
        viewer.set_time("message_log_time", duration=log_time.end / 1e9, play_state="paused")
        time.sleep(3)
        s = viewer.get_state()

        for v in s.views:
            errors = [r for r in v.reports if r.severity == "error"]
            check(not errors, f"view {v.name!r} ({v.view_class} on {v.origin}) reports {errors}")
        by = {}
        for v in s.views:
            by.setdefault((v.view_class, v.origin), []).append(v)
        summary = sorted(f"{c} {o}" for c, o in by)
        ring = by.get(("3D", "/tca/ring"), [None])[0]
        spacetime = by.get(("2D", "/tca/spacetime"), [None])[0]
        series = by.get(("TimeSeries", "/tca/metrics"), [])
        check(ring is not None, f"no 3D view of /tca/ring: {summary}")
        # The view says what it shows: a ring, or an open road.
        kind = "road" if open_road else "ring"
        check(ring.name.split(" ")[0] == kind, f"the 3D view is named {ring.name!r} on a {kind}")
        check(spacetime is not None, f"no 2D view of /tca/spacetime: {summary}")
        check(len(series) == 2, f"not two time-series views of /tca/metrics: {summary}")

        shot(viewer, None, os.path.join(shots, "viewer.png"))
        img = shot(viewer, ring.view_id, os.path.join(shots, "ring.png"))
        w, h = img.size
        colours = {v: speed_colour(v, vmax) for v in range(vmax + 1)}
        counts = {v: 0 for v in colours}
        quadrants = set()
        coloured = []
        for y in range(h):
            for x in range(w):
                p = img.getpixel((x, y))
                for v, c in colours.items():
                    if near(p, c):
                        counts[v] += 1
                        quadrants.add((2 * x // w, 2 * y // h))
                        coloured.append((x, y))
                        break
        if lights:
            # The brake-light model: the rear point of a lit vehicle magenta.
            lit = sum(1 for y in range(h) for x in range(w) if near(img.getpixel((x, y)), BRAKE))
            check(lit >= 6, f"ring view shows {lit} brake-light pixels")
            print(f"brake lights: {lit} magenta pixels")
        seen = [v for v, n in counts.items() if n >= 6]
        check(len(seen) >= 3, f"ring view shows speed colours of speeds {seen} only (pixel counts {counts})")
        if open_road:
            halves = {q[0] for q in quadrants}
            check(halves == {0, 1}, f"coloured points only in halves {sorted(halves)} of the road")
        else:
            check(len(quadrants) == 4, f"coloured points only in quadrants {sorted(quadrants)}")
        if lanes > 1 and open_road:
            # The road's direction is the coloured pixels' principal axis;
            # across it, the road lanes are bands with empty rows between.
            xs, ys = [p[0] for p in coloured], [p[1] for p in coloured]
            mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
            sxx = sum((x - mx) ** 2 for x in xs)
            syy = sum((y - my) ** 2 for y in ys)
            sxy = sum((x - mx) * (y - my) for x, y in zip(xs, ys))
            a = 0.5 * math.atan2(2 * sxy, sxx - syy)
            across = sorted(-(x - mx) * math.sin(a) + (y - my) * math.cos(a) for x, y in coloured)
            bands = [[across[0]]]
            for d in across[1:]:
                if d - bands[-1][-1] > 2.0:
                    bands.append([])
                bands[-1].append(d)
            sizes = [len(b) for b in bands]
            check(len(bands) == lanes and all(n >= 20 for n in sizes),
                  f"coloured pixels across the road in {len(bands)} bands of {sizes}, not {lanes} road lanes")
            spacing = [round(sum(b) / len(b) - sum(c) / len(c), 1) for b, c in zip(bands[1:], bands)]
            print(f"road lanes: parallel bands of {sizes} pixels, {spacing} pixels apart")
        elif lanes > 1:
            # The ring's centre is the middle of its coloured pixels' box.
            xs, ys = [p[0] for p in coloured], [p[1] for p in coloured]
            cx, cy = (min(xs) + max(xs)) / 2, (min(ys) + max(ys)) / 2
            radii = sorted(((x - cx) ** 2 + (y - cy) ** 2) ** 0.5 for x, y in coloured)
            outer = radii[int(0.99 * (len(radii) - 1))]
            # Road lane l at (100 - 8 l) / 100 of the outer radius: count
            # the pixels near each, and none should fall halfway between.
            bands = [sum(1 for r in radii if abs(r / outer - (1 - 0.08 * l)) < 0.025) for l in range(lanes)]
            between = sum(1 for r in radii if any(abs(r / outer - (1 - 0.08 * l - 0.04)) < 0.008
                                                  for l in range(lanes - 1)))
            check(all(b >= 20 for b in bands), f"pixels near each road lane's circle: {bands}")
            check(between * 10 < min(bands), f"{between} pixels between the road lanes' circles ({bands} on them)")
            print(f"road lanes: pixels on circles {bands}, between {between}")

        st = shot(viewer, spacetime.view_id, os.path.join(shots, "spacetime.png")).convert("L")
        hist = st.histogram()
        dark, white = sum(hist[:40]), sum(hist[235:])
        check(dark > 100 and white > 1000, f"space-time view: {dark} dark and {white} white pixels")
        for i, v in enumerate(series):
            shot(viewer, v.view_id, os.path.join(shots, f"series-{i}.png"))
        print(f"ok: rerun {s.viewer_version}: views {summary}, no errors; "
              f"ring pixels per speed {counts}; screenshots in {shots}")
    finally:
        viewer.quit()


if __name__ == "__main__":
    main()
