"""Device emulators on pseudo-terminals, fed by the hangar simulator."""
