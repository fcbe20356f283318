"""The running daemon: receive frames and requests, call the pure core, send results."""
