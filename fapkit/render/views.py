"""The named camera views (a plain table, so that the ``fapkit render`` parser can offer them
without loading the compiled rasterizer)."""

#: Camera yaw in degrees for each named view (Camera.looking_at: +yaw shows the face's left side).
VIEWS = {"front": 0.0, "three-quarter": 30.0, "profile": 90.0}
