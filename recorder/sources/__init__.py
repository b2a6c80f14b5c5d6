"""Live sources: VLP-16 UDP sockets, the INS (serial, pty, UDP, TCP) and the recording session."""
