"""Files: one schema mechanism for every TOML file (scenario configs and the other TOML schemas), run directories,
atomic writes, path containment and motion-capture (Vicon) logs.
"""
