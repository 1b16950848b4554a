//! Datagrams the kernel dropped before the ground-station link read them: the `drops` column
//! of `/proc/net/udp` and `/proc/net/udp6` for the link's local port (a `udpin:` link's; an
//! outgoing link's port is the kernel's choice and is not known here). The socket's receive
//! queue overflows when datagrams come faster than the receive thread takes them.

/// The drops of every UDP socket bound to local `port`, from `/proc/net/udp{,6}`; `None`
/// where neither can be read (not Linux).
pub fn udp_drops(port: u16) -> Option<u64> {
    let tables = ["/proc/net/udp", "/proc/net/udp6"].map(std::fs::read_to_string);
    if tables.iter().all(Result::is_err) {
        return None;
    }
    Some(tables.iter().flatten().map(|t| drops_in(t, port)).sum())
}

/// The `drops` of the rows of table `text` whose local address has `port`.
fn drops_in(text: &str, port: u16) -> u64 {
    text.lines()
        .skip(1)
        .filter_map(|row| {
            let fields: Vec<&str> = row.split_whitespace().collect();
            let local_port = fields.get(1)?.rsplit_once(':')?.1;
            let ours = u16::from_str_radix(local_port, 16).ok()? == port;
            ours.then(|| fields.last()?.parse::<u64>().ok()).flatten()
        })
        .sum()
}

/// The local port of a `udpin:HOST:PORT` address.
pub fn udpin_port(address: &str) -> Option<u16> {
    address.strip_prefix("udpin:")?.rsplit_once(':')?.1.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_drops_of_our_port_are_read_from_the_kernel_table() {
        let table = "  sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode ref pointer drops\n\
            1: 0100007F:38D6 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 4242 2 0000000000000000 17\n\
            2: 0100007F:38D7 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 4243 2 0000000000000000 5\n";
        assert_eq!(drops_in(table, 14550), 17);
        assert_eq!(drops_in(table, 14551), 5);
        assert_eq!(drops_in(table, 1), 0);
        assert_eq!(udpin_port("udpin:127.0.0.1:14550"), Some(14550));
        assert_eq!(udpin_port("udpout:127.0.0.1:14550"), None);
    }

    #[test]
    fn a_socket_that_is_not_read_counts_what_overflowed_its_queue() {
        let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let port = socket.local_addr().unwrap().port();
        assert_eq!(udp_drops(port), Some(0));
        let sender = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        // 5 MB against a receive queue of a few hundred kB that nobody reads.
        for _ in 0..5000 {
            let _ = sender.send_to(&[0u8; 1000], ("127.0.0.1", port));
        }
        assert!(udp_drops(port).unwrap() > 1000, "{:?}", udp_drops(port));
    }
}
