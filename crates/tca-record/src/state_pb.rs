//! The protobuf encoding of `tca.State` straight from a [`View`]: gaps are
//! computed and varint-encoded in one pass, with no intermediate message.
//! The bytes are those prost would produce for the same `tca.State`
//! (fields in tag order, zero scalars and empty fields left out).

use tca_sim::View;

/// Appends the varint encoding of `v`.
#[inline]
fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push(v as u8 | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// Writes the varints of the space gaps into `scratch` (replacing its
/// contents).
fn gaps(view: &View<'_>, scratch: &mut Vec<u8>) {
    let x = view.positions;
    let n = x.len();
    scratch.clear();
    scratch.resize(n * 5, 0);
    let cells = view.cells;
    let mut at = 0;
    for i in 0..n {
        let (here, next) = (x[i], if i + 1 < n { x[i + 1] } else { x[0] });
        // Same rule as the engine: a lone vehicle sees K - 1 empty cells.
        let d = next.wrapping_sub(here).wrapping_sub(1);
        let mut g = if next > here {
            d
        } else {
            d.wrapping_add(cells)
        };
        // Gaps are mostly below 128: one byte, no loop.
        while g >= 0x80 {
            scratch[at] = g as u8 | 0x80;
            g >>= 7;
            at += 1;
        }
        scratch[at] = g as u8;
        at += 1;
    }
    scratch.truncate(at);
}

/// Appends the protobuf `tca.State` of `view` to `out`.
pub(crate) fn encode(view: &View<'_>, scratch: &mut Vec<u8>, out: &mut Vec<u8>) {
    let first = view.positions.first().copied().unwrap_or(0);
    if view.step != 0 {
        out.push(1 << 3);
        varint(out, view.step);
    }
    if view.cells != 0 {
        out.push(2 << 3);
        varint(out, u64::from(view.cells));
    }
    if first != 0 {
        out.push(3 << 3);
        varint(out, u64::from(first));
    }
    if !view.positions.is_empty() {
        gaps(view, scratch);
        out.push(4 << 3 | 2);
        varint(out, scratch.len() as u64);
        out.extend_from_slice(scratch);
        out.push(5 << 3 | 2);
        varint(out, view.speeds.len() as u64);
        out.extend_from_slice(view.speeds);
    }
}

#[cfg(test)]
mod tests {
    use prost::Message;
    use tca_schema::State;

    use super::*;

    fn check(step: u64, cells: u32, positions: &[u32], speeds: &[u8]) {
        let view = View {
            cells,
            step,
            positions,
            speeds,
        };
        let (mut scratch, mut ours) = (Vec::new(), Vec::new());
        encode(&view, &mut scratch, &mut ours);
        let mut state = State::default();
        state.fill_from_positions(step, cells, positions, speeds);
        assert_eq!(ours, state.encode_to_vec());
        assert_eq!(
            State::decode(&ours[..]).unwrap().positions().unwrap(),
            positions
        );
    }

    #[test]
    fn bytes_equal_prosts() {
        check(0, 10, &[], &[]);
        check(0, 10, &[0], &[0]);
        check(7, 1000, &[3], &[2]);
        // Wrap in ring order, a gap of 128 and more (two- and three-byte
        // varints) and a large step.
        check(
            u64::from(u32::MAX) * 3,
            100_000,
            &[99_990, 5, 300, 40_000],
            &[1, 5, 0, 2],
        );
    }
}
