"""Stand-ins for Blender UI objects that background mode does not give (helpers for the panel,
menu and preferences draw tests)."""

from __future__ import annotations


class RecordingLayout:
    """A stand-in for `UILayout`: records the properties and operators drawn (`log`) and the
    label texts (`labels`); nested rows, columns and boxes record into the same lists."""

    def __init__(self, log: list, labels: list | None = None):
        self.log = log
        self.labels = [] if labels is None else labels
        self.use_property_split = self.use_property_decorate = False
        self.enabled = self.active = True
        self.scale_y = 1.0

    def prop(self, data, name, **_kwargs):
        assert hasattr(data, name), name
        self.log.append(name)

    def operator(self, idname, **_kwargs):
        """Records `idname`; returns the operator's properties, as Blender does (a stand-in
        that takes any attribute: `.preset = "HIGH"`)."""
        self.log.append(idname)
        return type("OperatorProperties", (), {})()

    def label(self, text="", **_kwargs):
        assert isinstance(text, str)
        self.labels.append(text)

    def progress(self, factor=0.0, **_kwargs):
        assert 0.0 <= factor <= 1.0
        self.log.append("progress")

    def separator(self, **_kwargs):
        pass

    def row(self, **_kwargs):
        return self

    column = box = row


def draw(cls, context, log: list, labels: list | None = None, **attributes) -> None:
    """Run `cls.draw` (a Panel or AddonPreferences class) on a recording layout; `attributes`
    become attributes of the stand-in `self` (e.g. the preferences' properties)."""
    layout = RecordingLayout(log, labels)
    namespace = {"layout": layout, **attributes}
    if hasattr(cls, "_layout"):
        namespace["_layout"] = cls._layout
    stand_in = type("DrawStandIn", (), namespace)()
    cls.draw(stand_in, context)
