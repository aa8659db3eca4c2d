//! A listener on the wire: every UDP datagram (on any Ethernet-framed interface, the loopback
//! included) to the ports of one ROS_DOMAIN_ID (RTPS: 7400 + 250 * domain + 0..250), read from
//! an AF_PACKET socket while a run goes, as tshark would see it. Needs CAP_NET_RAW (root).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

/// The capture under way; [`Sniffer::stop`] returns the UDP payloads.
pub struct Sniffer {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<Vec<Vec<u8>>>,
}

/// The RTPS port range of `domain` (DDS-RTPS 9.6.1.1: PB 7400, DG 250).
pub fn rtps_ports(domain: u32) -> std::ops::Range<u16> {
    let base = 7400 + 250 * domain as u16;
    base..base + 250
}

impl Sniffer {
    /// Starts capturing; `Err` with the OS's word when the socket cannot be opened (not root).
    pub fn start(domain: u32) -> std::io::Result<Sniffer> {
        let fd = open_all()?;
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let ports = rtps_ports(domain);
        let thread = std::thread::spawn(move || {
            let mut got = Vec::new();
            let mut buf = vec![0u8; 65_536];
            while !flag.load(Ordering::Relaxed) {
                // SAFETY: fd is our open socket; buf is valid for its length.
                let n = unsafe { libc::recv(fd, buf.as_mut_ptr().cast(), buf.len(), 0) };
                if n <= 0 {
                    continue; // the 100 ms receive time-out, or an interrupted call
                }
                if let Some(p) = udp_payload(&buf[..n as usize], &ports) {
                    got.push(p.to_vec());
                }
            }
            // SAFETY: closing the socket this thread owns.
            unsafe { libc::close(fd) };
            got
        });
        Ok(Sniffer { stop, thread })
    }

    /// Ends the capture: the payloads of every datagram seen, in order.
    pub fn stop(self) -> Vec<Vec<u8>> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().expect("the capture thread")
    }
}

fn open_all() -> std::io::Result<i32> {
    let all = (libc::ETH_P_ALL as u16).to_be() as i32;
    // SAFETY: plain socket calls; every pointer is to a local of the right size.
    unsafe {
        let fd = libc::socket(libc::AF_PACKET, libc::SOCK_RAW, all);
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        // interface index 0: every interface
        let mut addr: libc::sockaddr_ll = std::mem::zeroed();
        addr.sll_family = libc::AF_PACKET as u16;
        addr.sll_protocol = all as u16;
        let len = std::mem::size_of::<libc::sockaddr_ll>() as u32;
        if libc::bind(fd, (&addr as *const libc::sockaddr_ll).cast(), len) < 0 {
            let e = std::io::Error::last_os_error();
            libc::close(fd);
            return Err(e);
        }
        let tv = libc::timeval {
            tv_sec: 0,
            tv_usec: 100_000,
        };
        let tv_len = std::mem::size_of::<libc::timeval>() as u32;
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVTIMEO,
            (&tv as *const libc::timeval).cast(),
            tv_len,
        );
        let room: libc::c_int = 16 << 20;
        let room_len = std::mem::size_of::<libc::c_int>() as u32;
        libc::setsockopt(
            fd,
            libc::SOL_SOCKET,
            libc::SO_RCVBUFFORCE,
            (&room as *const libc::c_int).cast(),
            room_len,
        );
        Ok(fd)
    }
}

/// The UDP payload of an Ethernet frame (loopback frames carry a zeroed Ethernet header) with an
/// IPv4 UDP datagram to a port in `ports`.
fn udp_payload<'a>(frame: &'a [u8], ports: &std::ops::Range<u16>) -> Option<&'a [u8]> {
    let ip = frame.get(14..)?;
    if frame.get(12..14)? != [0x08, 0x00] || ip.first()? >> 4 != 4 || *ip.get(9)? != 17 {
        return None;
    }
    let ihl = usize::from(ip[0] & 0x0f) * 4;
    let udp = ip.get(ihl..)?;
    let dst = u16::from_be_bytes([*udp.get(2)?, *udp.get(3)?]);
    ports.contains(&dst).then(|| udp.get(8..)).flatten()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_udp_payload_is_found_by_its_destination_port() {
        let mut f = vec![0u8; 12];
        f.extend([0x08, 0x00]); // IPv4
        f.extend([0x45, 0, 0, 0, 0, 0, 0, 0, 64, 17, 0, 0, 127, 0, 0, 1, 127, 0, 0, 1]);
        let port: u16 = 7400 + 250 * 3 + 12;
        f.extend([0x1c, 0x00]);
        f.extend(port.to_be_bytes());
        f.extend([0, 12, 0, 0]);
        f.extend(b"RTPS");
        assert_eq!(udp_payload(&f, &rtps_ports(3)), Some(&b"RTPS"[..]));
        assert_eq!(udp_payload(&f, &rtps_ports(4)), None, "another domain's port");
        f[14 + 9] = 6; // TCP
        assert_eq!(udp_payload(&f, &rtps_ports(3)), None);
    }
}
