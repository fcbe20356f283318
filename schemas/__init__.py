"""The wire contract shared by the daemon and every client: key names, ROS 2 CDR codecs,
JSON Schemas, Zenoh session helpers and bags."""
