"""Live vehicle links (adapters around :mod:`app.core`; the core never imports them)."""
