"""Rerun's environment, set when the observer package is imported: before any of its modules
imports Rerun, and inherited by the viewer this process spawns."""

import os

# Rerun's analytics pipeline (re_analytics, 0.41) does not start where `CI` is set: it has no
# RERUN_* switch, and `rerun analytics disable` would change the user's global configuration.
# `TELEMETRY_ENABLED=false` keeps its OpenTelemetry exporter off. The SDK itself opens no
# connection to any host.
RERUN_PRIVACY_ENV = {"CI": "1", "TELEMETRY_ENABLED": "false"}
for _k, _v in RERUN_PRIVACY_ENV.items():
    os.environ.setdefault(_k, _v)
# The live .rrd is written without a footer on purpose (see sinks.compact_rrd): no warning for that.
os.environ.setdefault("RUST_LOG", "warn,re_log_encoding::rrd::file_sink=error")
