"""The public API: what `accelcal` and each public module export, on purpose.

A change to these lists is a change to what users may import: make it here deliberately
(and in the README), never by accident. Every exported name exists, and every exported
function and class says what it does.
"""

from __future__ import annotations

import importlib
import inspect

import pytest

PUBLIC = {
    "accelcal": [
        "AccelcalError", "AccelcalWarning", "Calibration", "CalibrationResult",
        "ConvergenceError", "ImuCalibration", "InputError", "InsufficientDataError", "Notice",
        "Recording", "RecordingStream", "Status", "StillPeriods", "TemperatureTerms",
        "__version__", "allan", "calibrate", "calibrate_imu", "find_still", "plan", "read",
        "scan"],
    "accelcal.model": [
        "Calibration", "FORMAT_NAME", "FORMAT_VERSION", "MODELS", "RAW_UNITS",
        "STANDARD_GRAVITY", "TemperatureTerms", "UNITS", "calibration_document",
        "gravity_for_units"],
    "accelcal.recording": ["RAW_UNITS", "Recording", "RecordingStream", "concat"],
    "accelcal.still": [
        "Detection", "POSE_NAMES", "StillPeriods", "detect", "find_still", "still_from_points"],
    "accelcal.estimate": [
        "BandedNoise", "CHI2_1_MEDIAN", "DOP_GEOMETRY", "DOP_REFUSED", "DOP_WEAK", "DiagonalNoise",
        "Estimate", "HUBER_SCALE", "Identifiability", "Level", "LsqFit", "Problem", "Settled",
        "Whitener", "covariance", "dilution", "estimate", "extra_scatter", "identifiability",
        "least_squares", "propagate", "settle_scatter"],
    "accelcal.fit": [
        "CalibrationResult", "Coverage", "CrossAxisChoice", "Diagnostics", "FIT_MODELS",
        "LOSSES", "SOLVERS", "Status", "StillChoice", "TemperatureChoice", "ThresholdRaised",
        "Uncertainty", "WindowsShortened", "build_problem",
        "coverage_of",
        "ellipsoid_start", "fit", "fit_ggir", "newton_parts", "stated"],
    "accelcal.noise": [
        "AllanDeviation", "AxisNoise", "BIAS_INSTABILITY_FACTOR", "NoiseReport", "Reading",
        "TauSpec", "allan", "characterise", "check_still", "noise_readings", "simulate_noise",
        "simulate_rest"],
    "accelcal.gyro": [
        "FERRARIS_SECTIONS", "FerrarisResult", "GYRO_MODELS", "GyroCalibration",
        "GyroDiagnostics", "GyroResult", "GyroUncertainty", "ImuSimulation", "align",
        "calibrate_gyro", "ferraris", "ferraris_session", "imu_session", "move_residuals",
        "random_gyro", "sections_from_json"],
    "accelcal.mag": [
        "COVERAGE_MIN", "DOP_MAX", "FIELD_UNITS", "INTERFERENCE_SIGMA", "MAG_RAW_UNITS",
        "MAG_TARGET_SECTIONS", "MagCalibration", "MagCoverage", "MagDiagnostics", "MagPlan",
        "MagResult", "MagSimulation", "MagSuggestion", "MagUncertainty", "WmmField",
        "calibrate_mag", "coverage_of", "dip_residuals", "field_at", "imu_mag_session",
        "mag_session", "norm_residuals", "parse_field", "plan_mag", "random_mag",
        "section_of"],
    "accelcal.imu": ["GYRO_UNITS", "GyroOptions", "ImuCalibration", "ImuResult",
                     "calibrate_imu", "gyro_section", "join_gyro"],
    "accelcal.imu_calibration": ["ImuCalibration"],
    "accelcal.guide": ["Plan", "Suggestion", "Target", "describe_direction", "plan",
                       "sigma_text"],
    "accelcal.live": ["LiveSession", "LiveUpdate"],
    "accelcal.ggir": [
        "COLUMNS", "EXTRA_COLUMNS", "GgirCoefficients", "exact_form", "from_ggir", "parse_csv",
        "to_csv", "to_ggir"],
    "accelcal.options": [
        "FIT_MODELS", "FitOptions", "LOSSES", "RAW_UNITS", "ReadOptions", "SOLVERS",
        "StillOptions"],
    "accelcal.io": [
        "DEVICE_SUFFIXES", "POSE_NAMES", "TableWriter", "output_format", "read", "read_mag",
        "read_table", "scan", "scan_table", "write_table"],
    "accelcal.export": [
        "ExportResult", "FORMATS", "GYRO_FORMATS", "IMU_FORMATS", "export", "export_gyro",
        "export_imu", "kalibr_noise", "kalibr_noise_yaml", "parse", "parse_gyro", "parse_imu",
        "still_means", "still_temperatures"],
    "accelcal.report": [
        "figure_workers", "render_refusal", "render_report", "write_allan_plot",
        "write_refusal_report", "write_report"],
    "accelcal.simulate": [
        "Sensor", "Simulation", "free_living", "lab_session", "random_directions",
        "random_sensor", "tumble", "write_cwa", "write_gt3x"],
    "accelcal.batch": ["BatchProgress", "BatchRow", "Verdict", "batch", "exit_code",
                       "expand_inputs"],
    "accelcal.pipeline": [
        "calibrate", "calibrate_spec", "iter_calibrated", "sha256_of", "sha256_soon",
        "to_stream"],
    "accelcal.temperature": ["TemperatureDrift", "temperature_drift"],
    "accelcal.bounds": ["GYRO_GROUPS", "ImuBound", "TRIANGULAR_NAMES", "cramer_rao_bound",
                        "gyro_cramer_rao_bound", "gyro_errors", "gyro_sigmas",
                        "imu_cramer_rao_bound"],
    "accelcal.gravity": ["normal_gravity"],
    "accelcal.datasets": ["EXAMPLES", "SEED_ROWS", "write_examples"],
    "accelcal.cli": ["main", "run"],
}


@pytest.mark.parametrize("name", sorted(PUBLIC))
def test_each_public_module_exports_exactly_its_names(name):
    mod = importlib.import_module(name)
    assert sorted(mod.__all__) == sorted(PUBLIC[name])


@pytest.mark.parametrize("name", sorted(PUBLIC))
def test_every_exported_name_exists_and_says_what_it_does(name):
    mod = importlib.import_module(name)
    for attr in mod.__all__:
        obj = getattr(mod, attr)  # raises if __all__ names something missing
        if inspect.isfunction(obj) or inspect.isclass(obj):
            assert (obj.__doc__ or "").strip(), f"{name}.{attr} has no docstring"


def test_the_package_face_is_the_same_objects_as_the_modules():
    import accelcal
    from accelcal import fit, model, pipeline, recording, still

    assert accelcal.Calibration is model.Calibration
    assert accelcal.calibrate is pipeline.calibrate
    assert accelcal.find_still is still.find_still
    assert accelcal.CalibrationResult is fit.CalibrationResult
    assert accelcal.Recording is recording.Recording
    from accelcal import imu, imu_calibration

    assert accelcal.ImuCalibration is imu.ImuCalibration is imu_calibration.ImuCalibration


def test_the_version_is_the_packages_metadata():
    from importlib.metadata import version

    import accelcal

    assert accelcal.__version__ == version("accelcal")
