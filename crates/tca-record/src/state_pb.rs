//! The protobuf encoding of `tca.State` straight from a [`View`]: gaps are
//! computed and varint-encoded in one pass, with no intermediate message.
//! The bytes are those prost would produce for the same `tca.State`
//! (fields in tag order, zero scalars and empty fields left out).

use tca_sim::View;

use crate::{LaneRoad, Road};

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
/// contents). On an open road the last gap reaches the road's end.
fn gaps(view: &View<'_>, open: bool, scratch: &mut Vec<u8>) {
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
        } else if open {
            cells - 1 - here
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

/// Appends the protobuf `tca.State` of `view` (with `road`'s fields on an
/// open road, and the road lane of each vehicle of a ring of several road
/// lanes, `lanes`, empty otherwise; on an open road of several road lanes
/// `lane_road`'s fields, version 7) to `out`.
pub(crate) fn encode(
    view: &View<'_>,
    (road, lane_road): (Option<Road<'_>>, Option<LaneRoad<'_>>),
    lanes: &[u8],
    scratch: &mut Vec<u8>,
    out: &mut Vec<u8>,
) {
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
        // An open road of several road lanes lists its road lanes one
        // after another: its gaps wrap as a ring's of several road lanes.
        gaps(view, road.is_some(), scratch);
        out.push(4 << 3 | 2);
        varint(out, scratch.len() as u64);
        out.extend_from_slice(scratch);
        out.push(5 << 3 | 2);
        varint(out, view.speeds.len() as u64);
        out.extend_from_slice(view.speeds);
    }
    if let Some(road) = road {
        out.extend_from_slice(&[6 << 3, 1]);
        if road.next_id != 0 {
            out.push(7 << 3);
            varint(out, road.next_id);
        }
        if !road.exited.is_empty() {
            out.push(8 << 3 | 2);
            varint(out, road.exited.len() as u64);
            out.extend_from_slice(road.exited);
        }
    }
    if let Some(o) = lane_road {
        out.extend_from_slice(&[6 << 3, 1]);
        if !o.exited.is_empty() {
            out.push(8 << 3 | 2);
            varint(out, o.exited.len() as u64);
            out.extend_from_slice(o.exited);
        }
    }
    // Version 5: the brake lights, of the brake-light model only.
    if !view.states.is_empty() {
        out.push(9 << 3 | 2);
        varint(out, view.states.len() as u64);
        out.extend_from_slice(view.states);
    }
    // Version 6: the road lanes, of rings of several road lanes only.
    if !lanes.is_empty() {
        out.push(10 << 3 | 2);
        varint(out, lanes.len() as u64);
        out.extend_from_slice(lanes);
    }
    // Version 7: an open road of several road lanes.
    if let Some(o) = lane_road {
        packed(out, 11, o.ids, scratch);
        packed(out, 12, o.next_ids, scratch);
        if !o.exit_lanes.is_empty() {
            out.push(13 << 3 | 2);
            varint(out, o.exit_lanes.len() as u64);
            out.extend_from_slice(o.exit_lanes);
        }
        packed(out, 14, o.exit_ids, scratch);
    }
}

/// Appends field `tag` holding `list` as packed varints (nothing when it
/// is empty), through `scratch`.
fn packed(out: &mut Vec<u8>, tag: u8, list: &[u64], scratch: &mut Vec<u8>) {
    if list.is_empty() {
        return;
    }
    scratch.clear();
    for &n in list {
        varint(scratch, n);
    }
    out.push(tag << 3 | 2);
    varint(out, scratch.len() as u64);
    out.extend_from_slice(scratch);
}

#[cfg(test)]
mod tests {
    use prost::Message;
    use tca_schema::State;

    use super::*;

    /// A state of one-cell vehicles at `step` on `cells` cells, without
    /// brake lights.
    fn view<'a>(step: u64, cells: u32, positions: &'a [u32], speeds: &'a [u8]) -> View<'a> {
        View {
            cells,
            step,
            positions,
            speeds,
            length: 1,
            states: &[],
        }
    }

    /// Our bytes of `view` with the open-road parts `roads` and road lanes
    /// `lanes`.
    fn encoded(
        view: &View<'_>,
        roads: (Option<Road<'_>>, Option<LaneRoad<'_>>),
        lanes: &[u8],
    ) -> Vec<u8> {
        let (mut scratch, mut out) = (Vec::new(), Vec::new());
        encode(view, roads, lanes, &mut scratch, &mut out);
        out
    }

    fn check(step: u64, cells: u32, positions: &[u32], speeds: &[u8]) {
        let ours = encoded(&view(step, cells, positions, speeds), (None, None), &[]);
        let mut state = State::default();
        state.fill_from_positions(step, cells, positions, speeds);
        assert_eq!(ours, state.encode_to_vec());
        assert_eq!(
            State::decode(&ours[..]).unwrap().positions().unwrap(),
            positions
        );
    }

    fn check_open(cells: u32, positions: &[u32], speeds: &[u8], next_id: u64, exited: &[u8]) {
        let ours = encoded(
            &view(3, cells, positions, speeds),
            (Some(Road { next_id, exited }), None),
            &[],
        );
        let mut state = State::default();
        state.fill_open(3, cells, positions, speeds, next_id, exited);
        assert_eq!(ours, state.encode_to_vec());
        let back = State::decode(&ours[..]).unwrap();
        assert_eq!(back.positions().unwrap(), positions);
        assert_eq!(
            (back.open, back.next_id, &back.exit_speed[..]),
            (true, next_id, exited)
        );
    }

    /// Brake lights (schema version 5) are field 9, as prost writes it;
    /// without them the bytes are those of version 4.
    #[test]
    fn brake_lights_bytes_equal_prosts() {
        let (positions, speeds, lights) = (&[2, 9, 20][..], &[1, 3, 0][..], &[0, 1, 1][..]);
        let view = View {
            states: lights,
            ..view(4, 30, positions, speeds)
        };
        let ours = encoded(&view, (None, None), &[]);
        let mut state = State::default();
        state.fill_from_positions(4, 30, positions, speeds);
        let plain = state.encode_to_vec();
        state.brake = lights.to_vec();
        assert_eq!(ours, state.encode_to_vec());
        assert_eq!(State::decode(&ours[..]).unwrap().brake, lights);
        let unlit = View {
            states: &[],
            ..view
        };
        assert_eq!(encoded(&unlit, (None, None), &[]), plain);
        // And in JSON, where only a state with lights names them.
        let mut json = Vec::new();
        tca_schema::json::encode_state(&state, &mut json);
        assert_eq!(tca_schema::json::decode_state(&json).unwrap(), state);
        assert!(String::from_utf8_lossy(&json).ends_with(r#","brake":"AAEB"}"#));
    }

    /// Road lanes (schema version 6) are field 10, as prost writes it;
    /// vehicles in identity order may share a cell (in two road lanes) or
    /// come in any order, and still decode to their positions.
    #[test]
    fn road_lane_bytes_equal_prosts() {
        let (positions, speeds, lanes) = (
            &[20, 3, 3, 150, 0][..],
            &[1, 3, 0, 2, 5][..],
            &[1, 0, 1, 0, 0][..],
        );
        let ours = encoded(&view(9, 200, positions, speeds), (None, None), lanes);
        let mut state = State::default();
        state.fill_from_positions(9, 200, positions, speeds);
        state.lane = lanes.to_vec();
        assert_eq!(ours, state.encode_to_vec());
        let back = State::decode(&ours[..]).unwrap();
        assert_eq!(back.positions().unwrap(), positions);
        assert_eq!(back.lane, lanes);
    }

    /// An open road of several road lanes (schema version 7): its road
    /// lanes one after another, gaps wrapping between them, with the
    /// identities, next identities and leavers as prost writes them.
    #[test]
    fn open_road_lane_bytes_equal_prosts() {
        let one = 1u64 << 48;
        let (positions, speeds, lanes) = (&[3, 150][..], &[1, 3][..], &[0, 1][..]);
        let (ids, next_ids) = (&[5, one + 9][..], &[6, one + 300][..]);
        let left = LaneRoad {
            ids,
            next_ids,
            exited: &[4],
            exit_lanes: &[1],
            exit_ids: &[one + 2],
        };
        let none = LaneRoad {
            exited: &[],
            exit_lanes: &[],
            exit_ids: &[],
            ..left
        };
        for o in [left, none] {
            let LaneRoad {
                ids,
                next_ids,
                exited,
                exit_lanes,
                exit_ids,
            } = o;
            let ours = encoded(&view(9, 200, positions, speeds), (None, Some(o)), lanes);
            let mut state = State::default();
            state.fill_from_positions(9, 200, positions, speeds);
            state.open = true;
            state.exit_speed = exited.to_vec();
            state.lane = lanes.to_vec();
            state.id = ids.to_vec();
            state.lane_next_id = next_ids.to_vec();
            state.exit_lane = exit_lanes.to_vec();
            state.exit_id = exit_ids.to_vec();
            assert_eq!(ours, state.encode_to_vec());
            let back = State::decode(&ours[..]).unwrap();
            assert_eq!(back, state);
            assert_eq!(back.validate(), Ok(()));
            assert_eq!(back.positions().unwrap(), positions);
        }
    }

    #[test]
    fn open_road_bytes_equal_prosts() {
        check_open(10, &[], &[], 0, &[]);
        check_open(10, &[], &[], 4, &[3]);
        check_open(10, &[0, 9], &[0, 1], 2, &[]);
        check_open(1000, &[5, 200, 300], &[1, 5, 0], 1 << 40, &[5, 4]);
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
