//! Connecting an instance to a controller over UDP (issue 5): the datagram formats, the
//! bridge (`levsim-bridge`) and the controller's UDP transport (`levsim-controller --udp`).
pub mod datagram;
pub mod relay;
pub mod udp_transport;
