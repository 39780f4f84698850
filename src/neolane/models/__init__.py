"""Pure, compiled driver models: IDM car following, MOBIL and NEO incentives."""
