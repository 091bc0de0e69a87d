"""The companion program beside PX4 (motion capture to PX4: :mod:`.mocap`)."""

__all__: list[str] = []
