"""zenoh telemetry: key space and schema, non-blocking publisher, echo/record/replay/router, dashboard."""
