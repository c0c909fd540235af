"""Printers and print jobs: pure encoders (stack layer -> job bytes or files), transports chosen
by URI, simulated printers, and the crash-safe print journal. Not written yet; the stack folder
format they will read is :mod:`fab.exchange.stack_folder`."""
