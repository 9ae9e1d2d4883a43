//! CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, not reflected, no final xor; check value
//! 0x29B1 over the ASCII bytes `123456789`). The firmware's `proto.c` computes the same.

/// CRC-16/CCITT-FALSE of `data`, continuing from `crc` (start with [`CRC_INIT`]).
pub fn crc16_update(mut crc: u16, data: &[u8]) -> u16 {
    for &b in data {
        crc ^= (b as u16) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 { (crc << 1) ^ 0x1021 } else { crc << 1 };
        }
    }
    crc
}

/// The initial value of CRC-16/CCITT-FALSE.
pub const CRC_INIT: u16 = 0xFFFF;

/// CRC-16/CCITT-FALSE of `data`.
pub fn crc16(data: &[u8]) -> u16 {
    crc16_update(CRC_INIT, data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_value() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
        assert_eq!(crc16(b""), 0xFFFF);
        // Incremental equals one-shot.
        assert_eq!(crc16_update(crc16(b"1234"), b"56789"), 0x29B1);
    }
}
