"""The web supervisor: a viser app that renders a :class:`hybridnav.session.Session`.

``webui.app`` wires the server, ``webui.scene`` turns the world into scene nodes and
``webui.panels`` holds the GUI.  Nothing under ``hybridnav/`` imports this package except the
``hybridnav serve`` command, lazily.
"""
