//! The C harness written beside a generated controller (docs/deploying.md): a hosted peer
//! that speaks `levsim-bridge`'s UDP datagrams, a bare-metal Cortex-M4F firmware for QEMU's
//! MPS2-AN386 board that speaks the framed serial protocol, and the Makefile that builds
//! both with the generated code's flags.

/// (path in the output directory, contents).
pub const FILES: &[(&str, &str)] = &[
    ("README.md", include_str!("../c/README.md")),
    ("Makefile", include_str!("../c/Makefile")),
    ("levsim_udp_peer.c", include_str!("../c/levsim_udp_peer.c")),
    ("pil/startup.c", include_str!("../c/pil/startup.c")),
    ("pil/levsim_pil.c", include_str!("../c/pil/levsim_pil.c")),
    ("pil/mps2_an386.ld", include_str!("../c/pil/mps2_an386.ld")),
    (
        "pil/fake_bridge.py",
        include_str!("../c/pil/fake_bridge.py"),
    ),
];
