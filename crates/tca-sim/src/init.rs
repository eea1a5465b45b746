//! Initial conditions: where the vehicles start and how fast.

use rand_core::RngCore;

use crate::params::{Init, InitSpeed};
use crate::rng::below;

/// Positions of `n` vehicles on `cells` cells (n <= cells), strictly
/// increasing.
pub fn positions(init: Init, cells: u32, n: u32, rng: &mut impl RngCore) -> Vec<u32> {
    match init {
        Init::Homogeneous => (0..u64::from(n))
            .map(|i| (i * u64::from(cells) / u64::from(n)) as u32)
            .collect(),
        Init::Jam => (0..n).collect(),
        Init::Random => {
            // Selection sampling (Knuth's Algorithm S): each cell is taken
            // with probability (still needed) / (cells left), which gives a
            // uniform N-subset, already sorted, in O(K) time and O(N) memory.
            let mut out = Vec::with_capacity(n as usize);
            let mut needed = u64::from(n);
            for c in 0..cells {
                if needed == 0 {
                    break;
                }
                let left = u64::from(cells - c);
                if below(rng, left) < needed {
                    out.push(c);
                    needed -= 1;
                }
            }
            out
        }
    }
}

/// Initial speeds of `n` vehicles.
pub fn speeds(init: InitSpeed, vmax: u32, n: u32, rng: &mut impl RngCore) -> Vec<u8> {
    match init {
        InitSpeed::Zero => vec![0; n as usize],
        InitSpeed::Max => vec![vmax as u8; n as usize],
        InitSpeed::Random => (0..n)
            .map(|_| below(rng, u64::from(vmax) + 1) as u8)
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{INIT_STREAM, scalar_stream};

    #[test]
    fn homogeneous_spreads_evenly() {
        let mut rng = scalar_stream(0, INIT_STREAM);
        assert_eq!(
            positions(Init::Homogeneous, 10, 4, &mut rng),
            vec![0, 2, 5, 7]
        );
        assert_eq!(positions(Init::Jam, 10, 3, &mut rng), vec![0, 1, 2]);
    }

    #[test]
    fn random_positions_are_distinct_sorted_and_complete() {
        let mut rng = scalar_stream(3, INIT_STREAM);
        for n in [0, 1, 50, 99, 100] {
            let x = positions(Init::Random, 100, n, &mut rng);
            assert_eq!(x.len(), n as usize);
            assert!(x.windows(2).all(|w| w[0] < w[1]));
            assert!(x.iter().all(|&c| c < 100));
        }
    }

    #[test]
    fn random_positions_are_uniform_over_cells() {
        // Each of 10 cells should hold a vehicle in about 30% of draws.
        let mut rng = scalar_stream(5, INIT_STREAM);
        let mut hits = [0u32; 10];
        for _ in 0..20_000 {
            for c in positions(Init::Random, 10, 3, &mut rng) {
                hits[c as usize] += 1;
            }
        }
        for h in hits {
            assert!((5_700..6_300).contains(&h), "{hits:?}");
        }
    }
}
