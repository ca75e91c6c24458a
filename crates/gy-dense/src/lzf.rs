//! LZF decompression, for PCL's `DATA binary_compressed` PCD files (which PCL's own tools
//! write). Hand-written: the format is a dozen lines and no maintained crate exposes a
//! bounds-checked decoder for it.

/// Decompress `input` into exactly `expected` bytes, or say where the stream is corrupt.
pub fn decompress(input: &[u8], expected: usize) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(expected);
    let mut ip = 0;
    while ip < input.len() {
        let ctrl = input[ip] as usize;
        ip += 1;
        if ctrl < 32 {
            // A literal run of ctrl + 1 bytes.
            let len = ctrl + 1;
            let run = input
                .get(ip..ip + len)
                .ok_or_else(|| format!("LZF literal run past the end at byte {ip}"))?;
            out.extend_from_slice(run);
            ip += len;
        } else {
            // A back reference: length in the top 3 bits (7 = extended), offset in the rest.
            let mut len = ctrl >> 5;
            if len == 7 {
                len += *input.get(ip).ok_or("LZF length byte missing")? as usize;
                ip += 1;
            }
            let low = *input.get(ip).ok_or("LZF offset byte missing")? as usize;
            ip += 1;
            let back = ((ctrl & 0x1f) << 8) + low + 1;
            if back > out.len() {
                return Err(format!("LZF back reference before the start at byte {ip}"));
            }
            let from = out.len() - back;
            // Byte by byte: the copy may overlap what it writes.
            for k in 0..len + 2 {
                let b = out[from + k];
                out.push(b);
            }
        }
        if out.len() > expected {
            return Err(format!(
                "LZF data decompresses to more than the {expected} bytes announced"
            ));
        }
    }
    if out.len() != expected {
        return Err(format!(
            "LZF data decompresses to {} bytes, {expected} announced",
            out.len()
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn literal_and_back_reference() {
        // "abcabcabc": literal "abc" then a back reference of 6 bytes, 3 back.
        let data = [2, b'a', b'b', b'c', (4 << 5), 2];
        assert_eq!(decompress(&data, 9).unwrap(), b"abcabcabc");
    }

    #[test]
    fn corrupt_streams_are_errors() {
        assert!(decompress(&[5, b'a'], 6).is_err());
        assert!(decompress(&[(1 << 5), 9], 3).is_err());
        assert!(decompress(&[0, b'a'], 2).is_err());
    }
}
