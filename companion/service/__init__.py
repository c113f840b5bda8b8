"""The on-vehicle service: the asyncio shell wiring camera, MAVSDK and rover link together."""
