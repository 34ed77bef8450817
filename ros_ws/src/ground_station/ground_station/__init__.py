"""ground_station: what an operator watches — the mission in rerun, and still PNG maps.

``frame`` describes one instant of a mission (plain numpy), ``recorder`` logs frames to rerun,
``snapshots`` draws them as PNG, ``node`` builds frames from a live mission over DDS. The
batch simulator builds the same frames (``firefleet.record_run``).
"""
