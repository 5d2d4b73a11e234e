"""The Processing algorithms "Plan coverage path" (deepway:plan) and "Export mission"
(deepway:export). Each builds a deepway command line, runs it with ``runner`` and turns its
output into Processing feedback and outputs."""

import shlex
from pathlib import Path

from processing.core.ProcessingConfig import ProcessingConfig
from qgis.core import (
    QgsFeatureSink,
    QgsProcessing,
    QgsProcessingAlgorithm,
    QgsProcessingException,
    QgsProcessingLayerPostProcessorInterface,
    QgsProcessingParameterBoolean,
    QgsProcessingParameterDefinition,
    QgsProcessingParameterEnum,
    QgsProcessingParameterFeatureSink,
    QgsProcessingParameterFile,
    QgsProcessingParameterFileDestination,
    QgsProcessingParameterNumber,
    QgsProcessingParameterRasterLayer,
    QgsProcessingParameterVectorLayer,
    QgsProcessingUtils,
    QgsProviderRegistry,
    QgsVectorLayer,
)
from qgis.PyQt.QtGui import QIcon

from .runner import (
    SETTING_EXECUTABLE,
    WARNING_PREFIX,
    DeepwayFailed,
    ProgressFilter,
    error_message,
    export_args,
    find_executable,
    plan_args,
    run_deepway,
)

WPL_FILTER = "MAVLink mission (*.waypoints)"
QGC_FILTER = "QGroundControl plan (*.plan)"
NAV2_FILTER = "Nav2 GPS waypoints (*.yaml)"


class _StoredStyle(QgsProcessingLayerPostProcessorInterface):
    """Processing loads output layers without a style; apply the QML deepway stored for the
    layer (in the GeoPackage it wrote), whatever format or temporary layer it was copied to.

    Processing runs a copy of the algorithm and drops it before it loads the outputs, so the
    post-processors are kept alive in _PENDING until they have run.
    """

    @classmethod
    def create(cls, qml_path):
        processor = cls()
        processor.qml_path = qml_path
        _PENDING.add(processor)
        return processor

    def postProcessLayer(self, layer, context, feedback):
        layer.loadNamedStyle(self.qml_path)
        layer.triggerRepaint()
        _PENDING.discard(self)


_PENDING = set()


def _file_of(layer, what):
    """The file behind a layer (a GeoPackage layer is ``file.gpkg|layername=...``)."""
    path = QgsProviderRegistry.instance().decodeUri(layer.providerType(), layer.source()).get("path")
    if not path or not Path(path).is_file():
        raise QgsProcessingException(
            f"{what} {layer.name()} is not a file deepway can read; save it to a file first")
    return path


def _stored_styles(gpkg):
    """{feature table: QML} of the default styles deepway stored in a GeoPackage, for the
    feature tables it holds (a table without a style maps to None)."""
    import sqlite3

    # (sqlite3.connect creates an empty file where there is none: a command that wrote no
    # GeoPackage, not a deepway, or an old one, ended in a traceback; a QA review)
    if not Path(gpkg).is_file() or Path(gpkg).stat().st_size == 0:
        raise QgsProcessingException(f"deepway wrote no GeoPackage at {gpkg}: is the deepway executable in the "
                                     "Processing options (Providers > DeepWay) a deepway?")
    try:
        with sqlite3.connect(Path(gpkg).resolve().as_uri() + "?mode=ro", uri=True) as con:  # (a path with ? or #)
            tables = [r[0] for r in con.execute("SELECT table_name FROM gpkg_contents WHERE data_type = 'features'")]
            try:
                styles = dict(con.execute("SELECT f_table_name, styleQML FROM layer_styles WHERE useAsDefault"))
            except sqlite3.OperationalError:  # no styles stored: QGIS styles it by default
                styles = {}
    except sqlite3.Error as exc:
        raise QgsProcessingException(f"{gpkg} is not a GeoPackage deepway wrote ({exc})") from None
    return {t: styles.get(t) for t in tables}


class _DeepwayAlgorithm(QgsProcessingAlgorithm):
    def createInstance(self):
        return type(self)()

    def icon(self):
        return QIcon(str(Path(__file__).with_name("icon.svg")))

    def _number(self, parameters, name, context):
        """An optional number: None when left empty (deepway then uses its own default)."""
        if parameters.get(name) in (None, ""):
            return None
        return self.parameterAsDouble(parameters, name, context)

    def _file(self, parameters, name, context):
        return self.parameterAsFileOutput(parameters, name, context) or ""

    def _run(self, args, feedback):
        progress = ProgressFilter()

        def on_line(line):
            percent, shown = progress(line)
            if percent is not None:
                feedback.setProgress(percent)
            if shown is None:
                return
            if shown.startswith(WARNING_PREFIX):
                feedback.reportError(shown, False)
            else:
                feedback.pushConsoleInfo(shown)

        try:
            executable = find_executable(ProcessingConfig.getSetting(SETTING_EXECUTABLE) or "")
            feedback.pushCommandInfo(shlex.join([executable, *args]))
            result = run_deepway(executable, args, on_line, feedback.isCanceled)
        except DeepwayFailed as exc:
            raise QgsProcessingException(str(exc)) from None
        if result.incomplete:
            feedback.reportError(error_message(result), False)
        elif result.returncode != 0:
            raise QgsProcessingException(error_message(result))
        return result


class PlanAlgorithm(_DeepwayAlgorithm):
    INPUT = "INPUT"
    ROW_SPACING = "ROW_SPACING"
    CLEARANCE = "CLEARANCE"
    CONF_THRESHOLD = "CONF_THRESHOLD"
    INVERT = "INVERT"
    MAVLINK = "MAVLINK"
    QGC = "QGC"
    PATH = "PATH"
    WAYPOINTS = "WAYPOINTS"
    ROWS = "ROWS"
    LANES = "LANES"
    LEFT_OUT = "LEFT_OUT"
    # the vehicle (issue 17), as deepway plan's options of the same names
    ROBOT = "ROBOT"
    ROBOT_WIDTH = "ROBOT_WIDTH"
    MARGIN = "MARGIN"
    TURNING_RADIUS = "TURNING_RADIUS"
    REVERSE = "REVERSE"
    HEADLAND = "HEADLAND"
    TOLERANCE = "TOLERANCE"
    PLANNER = "PLANNER"
    REVERSE_CHOICES = (None, True, False)  # the REVERSE enum's values: robot file / default, yes, no
    PLANNER_CHOICES = ("", "vehicle")  # "": deepway picks (grid unless a vehicle option is given)
    # (sink, title, geometry type); the sink's table in the GeoPackage deepway writes is key.lower()
    LAYERS = (
        (PATH, "Coverage path", QgsProcessing.TypeVectorLine),
        (WAYPOINTS, "Waypoints", QgsProcessing.TypeVectorPoint),
        (ROWS, "Rows (centre lines)", QgsProcessing.TypeVectorLine),
        (LANES, "Lanes (centre lines, in route order)", QgsProcessing.TypeVectorLine),
        (LEFT_OUT, "Lanes left out (the vehicle cannot drive them)", QgsProcessing.TypeVectorLine),
    )
    OPTIONAL_LAYERS = (ROWS, LANES, LEFT_OUT)

    def name(self):
        return "plan"

    def displayName(self):
        return "Plan coverage path"

    def shortHelpString(self):
        return (
            "Finds the row ends of a vineyard or orchard in an occupancy-mask raster with the "
            "DeepWay network and plans a collision-free coverage path through them "
            "(runs <i>deepway plan</i>). Writes the layers <b>path</b> (a line "
            "with direction arrows), <b>waypoints</b> (labelled by order, coloured by row end "
            "A/B), <b>rows</b> (row centre lines, green), <b>lanes</b> (lane centre lines, "
            "dashed, labelled by their order in the route) and <b>left out</b> (the lanes the "
            "vehicle cannot drive, red), and optionally MAVLink and "
            "QGroundControl missions, in any vector format or as temporary layers (styled when "
            "loaded); an existing file of "
            "that name is replaced. Any vehicle option (a vehicle file, width, margin, "
            "clearance, turning radius, reverse, headland) plans for that vehicle. Empty "
            "parameters take the vehicle file's values or deepway's defaults (see "
            "<i>deepway plan --help</i>).")

    def initAlgorithm(self, config=None):
        self.addParameter(QgsProcessingParameterRasterLayer(
            self.INPUT, "Field raster (occupancy mask of the rows)"))
        self.addParameter(QgsProcessingParameterNumber(
            self.ROW_SPACING, "Row spacing override (m; empty: estimated from the mask)",
            QgsProcessingParameterNumber.Double, optional=True, minValue=0.0))
        self.addParameter(QgsProcessingParameterNumber(
            self.CLEARANCE, "Clearance from the rows (m; empty: half the vehicle width + margin)",
            QgsProcessingParameterNumber.Double, optional=True, minValue=0.0))
        self.addParameter(QgsProcessingParameterNumber(
            self.CONF_THRESHOLD, "Waypoint confidence threshold (0-1; empty: deepway's default)",
            QgsProcessingParameterNumber.Double, optional=True, minValue=0.0, maxValue=1.0))
        self.addParameter(QgsProcessingParameterBoolean(
            self.INVERT, "Rows are the zero pixels (default: rows are non-zero)", False))
        self._vehicle_parameters()
        for key, title, kind in self.LAYERS:
            optional = key in self.OPTIONAL_LAYERS
            self.addParameter(QgsProcessingParameterFeatureSink(key, title, kind, optional=optional))
        self.addParameter(QgsProcessingParameterFileDestination(
            self.MAVLINK, "MAVLink mission", WPL_FILTER, optional=True, createByDefault=False))
        self.addParameter(QgsProcessingParameterFileDestination(
            self.QGC, "QGroundControl plan", QGC_FILTER, optional=True, createByDefault=False))

    def _vehicle_parameters(self):
        """The vehicle options of deepway plan (README "Vehicles"); the clearance is above."""
        def number(key, title, advanced=False):
            param = QgsProcessingParameterNumber(key, title, QgsProcessingParameterNumber.Double,
                                                 optional=True, minValue=0.0)
            add(param, advanced)

        def add(param, advanced=False):
            if advanced:
                param.setFlags(param.flags() | QgsProcessingParameterDefinition.FlagAdvanced)
            self.addParameter(param)

        add(QgsProcessingParameterFile(
            self.ROBOT, "Vehicle file (robot.toml; the options below override it)",
            QgsProcessingParameterFile.File, "toml",
            optional=True))
        number(self.ROBOT_WIDTH, "Vehicle width (m; empty: 0.6)")
        number(self.TURNING_RADIUS, "Turning radius (m; empty: 0, pivot turns)")
        add(QgsProcessingParameterEnum(
            self.REVERSE, "May the vehicle reverse in the headland (three-point turns)",
            ["as the vehicle file says (default: no)", "yes", "no"], defaultValue=0))
        number(self.MARGIN, "Margin added to half the width for the default clearance (m; empty: 0)",
               advanced=True)
        number(self.HEADLAND, "Headland: unmapped ground within this many m of the rows may be driven "
               "(empty: 0)", advanced=True)
        number(self.TOLERANCE, "Missions' lateral tolerance (m; empty: 0.05)", advanced=True)
        add(QgsProcessingParameterEnum(
            self.PLANNER, "Planner", ["grid, or vehicle when a vehicle option is given (default)",
                                      "vehicle"], defaultValue=0), advanced=True)

    def processAlgorithm(self, parameters, context, feedback):
        raster = self.parameterAsRasterLayer(parameters, self.INPUT, context)
        if raster is None:
            raise QgsProcessingException("no field raster given")
        output = QgsProcessingUtils.generateTempFilename("deepway_plan.gpkg")
        missions = {name: self._file(parameters, name, context) for name in (self.MAVLINK, self.QGC)}
        number = {key: self._number(parameters, key, context) for key in (
            self.ROW_SPACING, self.CLEARANCE, self.CONF_THRESHOLD, self.ROBOT_WIDTH, self.MARGIN,
            self.TURNING_RADIUS, self.HEADLAND, self.TOLERANCE)}
        self._run(plan_args(
            _file_of(raster, "raster"), output,
            mavlink=missions[self.MAVLINK], qgc=missions[self.QGC],
            row_spacing=number[self.ROW_SPACING], clearance=number[self.CLEARANCE],
            conf_threshold=number[self.CONF_THRESHOLD],
            invert=self.parameterAsBoolean(parameters, self.INVERT, context),
            robot=self.parameterAsFile(parameters, self.ROBOT, context) or "",
            robot_width=number[self.ROBOT_WIDTH], margin=number[self.MARGIN],
            turning_radius=number[self.TURNING_RADIUS],
            reverse=self.REVERSE_CHOICES[self.parameterAsEnum(parameters, self.REVERSE, context)],
            headland=number[self.HEADLAND], tolerance=number[self.TOLERANCE],
            planner=self.PLANNER_CHOICES[self.parameterAsEnum(parameters, self.PLANNER, context)]),
            feedback)
        styles = _stored_styles(output)
        results = dict(missions)
        for key, _, _ in self.LAYERS:
            table = key.lower()
            if table not in styles:  # rows, lanes and left_out: only when deepway wrote some
                continue
            source = QgsVectorLayer(f"{output}|layername={table}", table, "ogr")
            sink, dest = self.parameterAsSink(parameters, key, context, source.fields(), source.wkbType(),
                                              source.crs())  # fmt: skip
            if sink is None:  # an optional output the user turned off
                continue
            if not sink.addFeatures(list(source.getFeatures()), QgsFeatureSink.FastInsert):
                raise QgsProcessingException(f"cannot write the {table} layer: {sink.lastError()}")
            del sink  # flushes a file output
            results[key] = dest
            if styles[table] and context.willLoadLayerOnCompletion(dest):
                qml = Path(QgsProcessingUtils.generateTempFilename(f"{table}.qml"))
                qml.write_text(styles[table], encoding="utf-8")
                context.layerToLoadOnCompletionDetails(dest).setPostProcessor(_StoredStyle.create(str(qml)))
        return results


class ExportAlgorithm(_DeepwayAlgorithm):
    INPUT = "INPUT"
    WAYPOINTS = "WAYPOINTS"
    MAVLINK = "MAVLINK"
    QGC = "QGC"
    NAV2 = "NAV2"
    ALTITUDE = "ALTITUDE"
    SPEED = "SPEED"

    def name(self):
        return "export"

    def displayName(self):
        return "Export mission"

    def shortHelpString(self):
        return (
            "Writes robot missions from a coverage path written by <i>Plan coverage path</i> "
            "or <i>deepway plan</i> (runs <i>deepway export</i>): a MAVLink WPL file, a "
            "QGroundControl .plan and a ROS 2 Nav2 GPS waypoints YAML. Choose at least one. "
            "Empty altitude and speed take deepway's defaults.")

    def initAlgorithm(self, config=None):
        self.addParameter(QgsProcessingParameterVectorLayer(
            self.INPUT, "Coverage path", [QgsProcessing.TypeVectorLine]))
        self.addParameter(QgsProcessingParameterVectorLayer(
            self.WAYPOINTS, "Waypoints: lane ends to keep (empty: those in the path's GeoPackage "
            "or KML)", [QgsProcessing.TypeVectorPoint], optional=True))
        self.addParameter(QgsProcessingParameterNumber(
            self.ALTITUDE, "Altitude above home (m; empty: deepway's default)",
            QgsProcessingParameterNumber.Double, optional=True))
        self.addParameter(QgsProcessingParameterNumber(
            self.SPEED, "Speed (m/s; empty: no speed command)",
            QgsProcessingParameterNumber.Double, optional=True, minValue=0.0))
        for name, title, file_filter in ((self.MAVLINK, "MAVLink mission", WPL_FILTER),
                                         (self.QGC, "QGroundControl plan", QGC_FILTER),
                                         (self.NAV2, "Nav2 GPS waypoints", NAV2_FILTER)):
            self.addParameter(QgsProcessingParameterFileDestination(
                name, title, file_filter, optional=True, createByDefault=False))

    def processAlgorithm(self, parameters, context, feedback):
        layer = self.parameterAsVectorLayer(parameters, self.INPUT, context)
        if layer is None:
            raise QgsProcessingException("no coverage path layer given")
        missions = {name: self._file(parameters, name, context)
                    for name in (self.MAVLINK, self.QGC, self.NAV2)}
        if not any(missions.values()):
            raise QgsProcessingException(
                "choose at least one mission file (MAVLink, QGroundControl or Nav2)")
        waypoints = self.parameterAsVectorLayer(parameters, self.WAYPOINTS, context)
        self._run(export_args(
            _file_of(layer, "layer"), mavlink=missions[self.MAVLINK], qgc=missions[self.QGC],
            nav2=missions[self.NAV2], waypoints=_file_of(waypoints, "layer") if waypoints else "",
            altitude=self._number(parameters, self.ALTITUDE, context),
            speed=self._number(parameters, self.SPEED, context)), feedback)
        return missions
