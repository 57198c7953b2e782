"""Code generated from firmware_bridge/ehgo_bridge.xml by `python -m firmware_bridge.generate`.

Do not edit: change the XML and regenerate (tests/test_firmware_bridge_dialect.py checks
that the committed module matches the generator's output).
"""
