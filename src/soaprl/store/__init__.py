"""Where soaprl keeps what it records: session files (SQLite), the one results store, SQLite helpers."""
