"""Checks tools/foxglove-layout.json against the config keys and values
Foxglove's (and Lichtblick's) panels actually read.

usage: check_foxglove_layout.py LAYOUT.json

The key sets below are those of the panels' config types in the open
Foxglove Studio code base as continued by Lichtblick
(packages/suite-base/src/panels/...: ThreeDeeRender/IRenderer.ts
RendererConfig and ImageModeConfig, ThreeDeeRender/camera.ts CameraState,
ThreeDeeRender/renderables/pointExtensionUtils.ts and colorMode.ts for a
point cloud topic, Plot/utils/config.ts PlotConfig and PlotPath,
RawMessagesCommon/types.ts RawMessagesPanelConfig), the playback speeds of
components/PlaybackSpeedControls.tsx, and the panel title key of each app
(Foxglove: foxglovePanelTitle, Lichtblick: lichtblickPanelTitle). A key
outside these sets is ignored by the app, so it is an error here. The
check also follows every message path to a real topic and field, and
that the orthographic camera frames the drawn road (radius 100 units
whatever K; an orthographic view is `distance` units tall).
"""

import json
import re
import sys
from pathlib import Path

from common import check

ROOT = Path(__file__).resolve().parents[2]
TITLE = {"foxglovePanelTitle", "lichtblickPanelTitle"}
RENDERER = {"cameraState", "followTf", "followMode", "scene", "publish", "transforms", "topics",
            "layers", "imageMode"}
CAMERA = {"distance", "perspective", "phi", "target", "targetOffset", "targetOrientation",
          "thetaOffset", "fovy", "near", "far"}
SCENE = {"enableStats", "backgroundColor", "labelScaleFactor", "ignoreColladaUpAxis", "meshUpAxis",
         "mainLightMode", "directionalLightIntensity", "hemisphereLightIntensity", "transforms",
         "syncCamera", "topicsVisible"}
PUBLISH = {"type", "poseTopic", "pointTopic", "poseEstimateTopic", "poseEstimateXDeviation",
           "poseEstimateYDeviation", "poseEstimateThetaDeviation"}
COLOR_MODE = {"colorMode", "flatColor", "colorField", "gradient", "colorMap", "explicitAlpha",
              "minValue", "maxValue"}
POINTS = {"visible", "frameLocked", "pointSize", "pointShape", "decayTime"} | COLOR_MODE
COLOR_MODES = {"flat", "gradient", "colormap", "rgb", "rgba", "rgba-fields"}
IMAGE_MODE = {"imageTopic", "calibrationTopic", "annotations", "synchronize", "rotation",
              "brightness", "contrast", "flipHorizontal", "flipVertical"} | COLOR_MODE
PLOT = {"paths", "minXValue", "maxXValue", "minYValue", "maxYValue", "showLegend", "legendDisplay",
        "showPlotValuesInLegend", "showXAxisLabels", "showYAxisLabels", "isSynced", "xAxisVal",
        "xAxisPath", "xAxisLabel", "yAxisLabel", "followingViewWidth", "sidebarDimension"}
PLOT_PATH = {"value", "enabled", "color", "label", "timestampMethod", "showLine", "lineSize"}
RAW = {"diffEnabled", "diffMethod", "diffTopicPath", "expansion", "showFullMessageForDiff",
       "topicPath", "fontSize"}
PANELS = {"3D": RENDERER, "Image": RENDERER, "Plot": PLOT, "RawMessages": RAW, "SourceInfo": set()}
SPEEDS = [0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 0.8, 1, 2, 3, 5]
TOP = {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"}
RING_RADIUS = 100.0


def keys(obj, allowed, where):
    extra = set(obj) - allowed
    check(not extra, f"{where}: keys {sorted(extra)} are not read by the panel")


def proto_fields(name):
    text = (ROOT / "schemas" / "proto" / "tca" / f"{name}.proto").read_text()
    return set(re.findall(r"^\s*(?:repeated\s+)?\w+\s+(\w+)\s*=\s*\d+\s*;", text, re.M))


def leaves(node, where="layout"):
    if isinstance(node, str):
        return [node]
    keys(node, {"direction", "first", "second", "splitPercentage"}, where)
    check(node.get("direction") in ("row", "column"), f"{where}: direction {node.get('direction')}")
    check(0 < node.get("splitPercentage", 50) < 100, f"{where}: splitPercentage")
    return leaves(node["first"], where + ".first") + leaves(node["second"], where + ".second")


def main():
    layout = json.loads(Path(sys.argv[1]).read_text())
    keys(layout, TOP, "layout file")
    speed = layout["playbackConfig"]["speed"]
    check(speed in SPEEDS, f"playback speed {speed} is not one the app offers ({SPEEDS})")
    topics = {"/tca/state": proto_fields("state"), "/tca/metrics": proto_fields("metrics"),
              "/tca/ring": None, "/tca/spacetime": None}
    panels = layout["configById"]
    used = leaves(layout["layout"])
    check(sorted(used) == sorted(panels), f"layout shows {sorted(used)}, configs {sorted(panels)}")
    kinds = set()
    for pid, cfg in panels.items():
        kind = pid.split("!")[0]
        check(kind in PANELS, f"{pid}: unknown panel type")
        kinds.add(kind)
        keys(cfg, PANELS[kind] | TITLE, pid)
        check(TITLE <= set(cfg), f"{pid}: no panel title")
        if kind == "3D":
            cam = cfg["cameraState"]
            keys(cam, CAMERA, f"{pid}.cameraState")
            keys(cfg["scene"], SCENE, f"{pid}.scene")
            keys(cfg["publish"], PUBLISH, f"{pid}.publish")
            check(cfg["followMode"] in ("follow-pose", "follow-position", "follow-none"), f"{pid}: followMode")
            check(cfg["followTf"] == "ring", f"{pid}: follows {cfg['followTf']}, the points are in frame ring")
            check(not cam["perspective"] and cam["phi"] == 0, f"{pid}: not a top-down orthographic view")
            # Orthographic: the view is `distance` units tall, centred on the target.
            check(2 * RING_RADIUS * 1.05 <= cam["distance"] <= 2 * RING_RADIUS * 1.5,
                  f"{pid}: distance {cam['distance']} does not frame a road of radius {RING_RADIUS}")
            check(cam["near"] < cam["far"] / 2, f"{pid}: the camera sits at far / 2, beyond near")
            for topic, t in cfg["topics"].items():
                check(topic == "/tca/ring", f"{pid}: topic {topic}")
                keys(t, POINTS, f"{pid}.topics.{topic}")
                check(t.get("colorMode") in COLOR_MODES, f"{pid}: colorMode {t.get('colorMode')}")
                check(t["colorMode"] == "rgba-fields", f"{pid}: not coloured by the recorded red/green/blue")
        if kind == "Image":
            keys(cfg["imageMode"], IMAGE_MODE, f"{pid}.imageMode")
            check(cfg["imageMode"]["imageTopic"] == "/tca/spacetime", f"{pid}: image topic")
        if kind == "Plot":
            check(cfg["xAxisVal"] in ("timestamp", "index", "custom", "currentCustom"), f"{pid}: xAxisVal")
            check(cfg["legendDisplay"] in ("floating", "top", "left", "none"), f"{pid}: legendDisplay")
            for p in cfg["paths"]:
                keys(p, PLOT_PATH, f"{pid}.paths")
                check(p["timestampMethod"] in ("receiveTime", "headerStamp"), f"{pid}: timestampMethod")
                topic, field = p["value"].split(".", 1)
                check(field in (topics.get(topic) or ()), f"{pid}: {p['value']} is no field of a tca topic")
        if kind == "RawMessages":
            check(cfg["topicPath"] in topics, f"{pid}: topic {cfg['topicPath']}")
            check(cfg["diffMethod"] in ("custom", "previous message"), f"{pid}: diffMethod")
    plots = [c for p, c in panels.items() if p.startswith("Plot!")]
    speed_plots = [c for c in plots if any(p["value"].endswith(".mean_speed") for p in c["paths"])]
    check(len(speed_plots) == 1 and len(speed_plots[0]["paths"]) == 1,
          "the mean speed (ten times the other values) is not on a plot of its own")
    check({"3D", "Image", "Plot", "RawMessages"} <= kinds, f"panels {sorted(kinds)}")
    print(f"ok: {sys.argv[1]}: {len(panels)} panels ({', '.join(sorted(panels))}), keys and paths as read, "
          f"speed {speed}x, view {panels['3D!tcaring']['cameraState']['distance']} units tall")


if __name__ == "__main__":
    main()
