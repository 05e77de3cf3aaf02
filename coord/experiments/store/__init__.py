"""The SQLite result store and its migration."""
