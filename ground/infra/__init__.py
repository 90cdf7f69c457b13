"""Infrastructure the ground station stands on: the MCAP session record, the firmware
process of software-in-the-loop runs, the firmware file set, TOML loading with errors."""
