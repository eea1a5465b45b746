"""Writes tools/tca.rbl, the rerun blueprint for tca recordings of rings,
and with --road tools/tca-road.rbl, the one for open roads, with rerun's
blueprint API.

usage: python tools/rerun-blueprint.py [--road] [OUT.rbl]
       (default: tools/tca.rbl, with --road tools/tca-road.rbl)

The blueprint belongs to the application id "tca", which the README's
command gives the converted recording (`rerun mcap convert
--application-id tca`). Its layout: the ring (or the open road) seen from
above, framed to the drawn road (radius 100 units whatever K, an open road
as long as the ring is wide, see crates/tca-record), the space-time image
below it, and on the right two time series from the /tca/metrics struct
column: density and flow in one, the mean speed (about ten times larger)
in its own. The two blueprints differ only in the name of the 3D view,
which says what it shows.
"""

import sys
from pathlib import Path

import rerun as rr
import rerun.blueprint as rrb
from rerun.blueprint.encodings import ComponentSourceKind, VisualizerComponentMapping

APPLICATION_ID = "tca"
# Radius of the drawn ring and half length of a drawn open road, in scene
# units (tca_record::RING_RADIUS).
RING_RADIUS = 100.0
METRICS = "/tca/metrics"
METRICS_COLUMN = "tca.Metrics:message"


def series(field, label, colour):
    """A line of one field of the metrics struct."""
    return rr.SeriesLines(names=label, colors=[colour], widths=[1.5]).visualizer(
        mappings=[
            VisualizerComponentMapping(
                target="Scalars:scalars",
                source_kind=ComponentSourceKind.SourceComponent,
                source_component=METRICS_COLUMN,
                selector=f".{field}",
            )
        ]
    )


def view_name(road):
    """The name of the 3D view: what it shows, and what its colours mean."""
    return ("road" if road else "ring") + " (colour: speed, red: stopped)"


def blueprint(road=False):
    ring = rrb.Spatial3DView(
        name=view_name(road),
        origin="/tca/ring",
        contents=["/tca/ring"],
        # Points a few pixels wide whatever the zoom, so that single
        # vehicles show on long roads too.
        defaults=[rr.Points3D.from_fields(radii=[-3.0])],
        # The points live in the recording's "ring" frame; viewing from it
        # needs no transform to rerun's root.
        spatial_information=rrb.SpatialInformation(target_frame="ring", show_axes=False),
        eye_controls=rrb.EyeControls3D(
            kind=rrb.Eye3DKind.Orbital,
            position=[0.0, 0.0, 2.3 * RING_RADIUS],
            look_target=[0.0, 0.0, 0.0],
            eye_up=[0.0, 1.0, 0.0],
        ),
        line_grid=rrb.LineGrid3D(visible=False),
    )
    spacetime = rrb.Spatial2DView(
        name="space-time (x right, time down)",
        origin="/tca/spacetime",
        contents=["/tca/spacetime"],
    )
    flow = rrb.TimeSeriesView(
        name="density and flow",
        origin=METRICS,
        contents=[METRICS],
        overrides={
            METRICS: [
                series("density", "density k", [31, 119, 180]),
                series("flow", "flow q (veh/s)", [255, 127, 14]),
            ]
        },
    )
    speed = rrb.TimeSeriesView(
        name="mean speed (cells/s)",
        origin=METRICS,
        contents=[METRICS],
        overrides={METRICS: [series("mean_speed", "mean speed v", [44, 160, 44])]},
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(ring, spacetime, row_shares=[3, 2]),
            rrb.Vertical(flow, speed),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="message_log_time"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.BlueprintPanel(state="collapsed"),
        collapse_panels=False,
    )


def main():
    args = sys.argv[1:]
    road = "--road" in args
    args = [a for a in args if a != "--road"]
    default = "tca-road.rbl" if road else "tca.rbl"
    out = Path(args[0]) if args else Path(__file__).with_name(default)
    blueprint(road).save(APPLICATION_ID, str(out))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
