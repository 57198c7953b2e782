"""The flight-controller link the companion flies through: the interface (`interface`: a
`Protocol` and the ids and rates every link shares), one module per implementation (`mavlink`;
`dds`: PX4's uXRCE-DDS; `split`: MAVLink attitude with DDS motors) and the factory that opens
the one a connection string names (`factory.open_fc_link`). The DDS message types and the
participant are in `companion.links.dds`."""
