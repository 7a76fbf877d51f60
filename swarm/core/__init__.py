"""The middleware every process stands on: messages, codec, key registry, bus (the only Zenoh user), clock, errors, run record, parameters, scenarios, credentials, process lifecycle."""
