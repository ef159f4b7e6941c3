//! MAVLink over a serial port at 57600 baud, a pty pair standing in for the
//! autopilot's TELEM2 line or an XBee in transparent mode.

mod link_common;

use std::ffi::CStr;
use std::fs::File;
use std::os::fd::{FromRawFd, OwnedFd};
use std::path::PathBuf;

use companion::link::{Address, LinkConfig, LinkEvent, MavLink};
use link_common::*;
use mavlink::dialects::ardupilotmega::MavMessage;
use tokio::io::AsyncWriteExt;

/// Opens a pty pair: (master, slave path). The slave is what the link opens.
fn openpty() -> (OwnedFd, PathBuf) {
    let mut master = 0;
    let mut slave = 0;
    let mut name = [0 as libc::c_char; 128];
    // SAFETY: the out-pointers are valid; a null termios/winsize means defaults.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            name.as_mut_ptr(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: openpty returned two open descriptors we now own.
    let (master, slave) = unsafe { (OwnedFd::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) };
    // SAFETY: openpty wrote a NUL-terminated name into the buffer.
    let path = unsafe { CStr::from_ptr(name.as_ptr()) }
        .to_string_lossy()
        .into_owned();
    // Keep the slave open in the test too: the pair then survives the link's reopen.
    std::mem::forget(slave);
    (master, PathBuf::from(path))
}

#[tokio::test]
async fn frames_cross_a_57600_baud_pty_both_ways() {
    let (master, path) = openpty();
    let mut link = MavLink::spawn(LinkConfig {
        name: "radio",
        address: Address::Serial {
            path: path.clone(),
            baud: 57600,
        },
        sysid: 4,
        compid: 191,
        signing: None,
    });
    assert!(matches!(
        next_event(&mut link, "port open").await,
        LinkEvent::Connected { epoch: 1 }
    ));
    let file = File::from(master);
    let mut far = tokio::fs::File::from_std(file.try_clone().unwrap());
    let mut far_w = tokio::fs::File::from_std(file);

    let mut bytes = b"+++ATCN\r".to_vec(); // modem noise before the first frame
    for seq in 0..5u8 {
        bytes.extend(autopilot_frame(seq, &heartbeat(u32::from(seq) * 100)));
    }
    far_w.write_all(&bytes).await.unwrap();
    far_w.flush().await.unwrap();
    let mut modes = Vec::new();
    while modes.len() < 5 {
        if let LinkEvent::Frame(f) = next_event(&mut link, "frames over the pty").await {
            match f.msg {
                MavMessage::HEARTBEAT(h) => modes.push(h.custom_mode),
                other => panic!("expected HEARTBEAT, got {other:?}"),
            }
        }
    }
    assert_eq!(modes, vec![0, 100, 200, 300, 400]);
    assert_eq!(link.stats().skipped_bytes, 8);

    for i in 0..4 {
        assert!(link.send(&command(i as f32)));
    }
    let got = read_frames(&mut far, 4).await;
    let params: Vec<f32> = got
        .iter()
        .map(|f| match f.decode().unwrap() {
            MavMessage::COMMAND_LONG(c) => c.param1,
            other => panic!("expected COMMAND_LONG, got {other:?}"),
        })
        .collect();
    assert_eq!(params, vec![0.0, 1.0, 2.0, 3.0]);
    assert!(got.iter().all(|f| f.header.system_id == 4));
}

#[tokio::test]
async fn the_line_hanging_up_is_a_disconnect() {
    let (master, path) = openpty();
    let mut link = MavLink::spawn(LinkConfig {
        name: "autopilot",
        address: Address::Serial { path, baud: 57600 },
        sysid: 4,
        compid: 191,
        signing: None,
    });
    assert!(matches!(
        next_event(&mut link, "port open").await,
        LinkEvent::Connected { epoch: 1 }
    ));
    // The far end goes away (a USB adapter unplugged hangs up the line the same way).
    drop(master);
    match next_event(&mut link, "hang-up").await {
        LinkEvent::Disconnected { epoch: 1, reason } => {
            assert!(
                reason.contains("read") || reason.contains("closed"),
                "{reason}"
            )
        }
        other => panic!("expected Disconnected, got {other:?}"),
    }
    assert!(!link.stats().connected);
    assert!(!link.send(&heartbeat(0)));
}

#[tokio::test]
async fn a_missing_device_is_retried_not_fatal() {
    let mut link = MavLink::spawn(LinkConfig {
        name: "radio",
        address: Address::Serial {
            path: "/dev/nonexistent-xbee".into(),
            baud: 57600,
        },
        sysid: 4,
        compid: 191,
        signing: None,
    });
    let r = tokio::time::timeout(std::time::Duration::from_millis(800), link.recv()).await;
    assert!(r.is_err(), "no event for a missing device: {r:?}");
    assert!(!link.stats().connected);
    assert!(!link.send(&heartbeat(0)));
}
