"""The emulated robot (Scout Mini, two ZED 2i, Livox Mid-360) on zenoh."""
