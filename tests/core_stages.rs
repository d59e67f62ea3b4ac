//! Each stage against a naive reference written here: KPConv against the literal double sum,
//! the grid hash (anchors) against a sort. (Conv vs the 7-loop conv, neighbours vs brute force,
//! rotated IoU vs vertex enumeration and NMS invariants are unit tests beside the code.)

use kpbev::rng::Rng;
use kpbev_core::internal::grid::anchors::{build_anchors, cell_of, Anchors};
use kpbev_core::internal::grid::hash::{slots_for, CellTable};
use kpbev_core::internal::model::config::Grid;
use kpbev_core::internal::model::weights::Packed;
use kpbev_core::internal::point::kpconv::{kpconv_at, Rows};

#[test]
fn kpconv_matches_the_double_sum() {
    let mut rng = Rng::new(11);
    for trial in 0..50 {
        let (k, c_in, c_out, n) = (1 + trial % 15, 1 + trial % 7, 1 + trial % 5, 1 + trial % 23);
        let rho = 2.5f32;
        let rho_k = rho / 2.5;
        let kp: Vec<f32> = (0..2 * k).map(|_| rng.uniform(-1.5, 1.5) as f32).collect();
        let w: Vec<f32> = (0..k * c_in * c_out).map(|_| rng.normal() as f32).collect();
        let bias: Vec<f32> = (0..c_out).map(|_| rng.normal() as f32).collect();
        let pos: Vec<f32> = (0..2 * n).map(|_| rng.uniform(-2.0, 2.0) as f32).collect();
        let feat: Vec<f32> = (0..n * c_in).map(|_| rng.normal() as f32).collect();
        let nb: Vec<u32> = (0..n as u32).collect();
        let q = [rng.uniform(-0.5, 0.5) as f32, rng.uniform(-0.5, 0.5) as f32];
        let layer = Packed { w: &w, bias: &bias, kernel_points: &kp, c_in, c_out };
        let mut acc = vec![0.0; k * c_in + c_out];
        let mut out = vec![0.0f32; c_out];
        kpconv_at(
            q,
            &nb,
            &pos,
            Rows { data: &feat, stride: c_in, offset: 0, channels: c_in },
            &layer,
            rho_k,
            &mut acc,
            &mut out,
        );
        for co in 0..c_out {
            // f_q = Σ_i Σ_k h_k(x_i − q) · (f_i W_k), then bias and ReLU, in f64.
            let mut s = bias[co] as f64;
            for i in 0..n {
                for kk in 0..k {
                    let dx = (pos[2 * i] - q[0]) as f64 - kp[2 * kk] as f64;
                    let dy = (pos[2 * i + 1] - q[1]) as f64 - kp[2 * kk + 1] as f64;
                    let h = (1.0 - (dx * dx + dy * dy).sqrt() / rho_k as f64).max(0.0);
                    for c in 0..c_in {
                        s += h * feat[i * c_in + c] as f64 * w[(kk * c_in + c) * c_out + co] as f64;
                    }
                }
            }
            let want = s.max(0.0);
            assert!(
                (out[co] as f64 - want).abs() <= 1e-4 * want.abs().max(1.0),
                "trial {trial}: {} vs {want}",
                out[co]
            );
        }
    }
}

#[test]
fn anchors_match_a_sort_of_the_cells() {
    let grid = Grid { x_min: -60.0, x_max: 60.0, y_min: -60.0, y_max: 60.0, cell: 0.5 };
    let mut rng = Rng::new(5);
    for trial in 0..30 {
        let n = 1 + trial * 37;
        let scale = trial % 4;
        // Clustered points so that cells hold several.
        let mut pos = Vec::new();
        for _ in 0..n {
            let c = (rng.uniform(-5.0, 5.0).round() * 7.0) as f32;
            pos.push(c + rng.uniform(-1.0, 1.0) as f32);
            pos.push(-c + rng.uniform(-1.0, 1.0) as f32);
        }
        let slots = slots_for(n);
        let (mut keys, mut vals) = (vec![0u64; slots], vec![0u32; slots]);
        let mut table = CellTable::new(&mut keys, &mut vals);
        let (mut cell, mut count, mut centroid) = (vec![0u32; n], vec![0u32; n], vec![0f32; 2 * n]);
        let mut anchors = Anchors { cell: &mut cell, count: &mut count, centroid: &mut centroid, len: 0 };
        let mut pa = vec![0u32; n];
        build_anchors(&grid, scale, &pos, n, &mut table, &mut anchors, &mut pa).expect("anchors");
        // Reference: sort (cell, point index), group.
        let w = grid.width(scale);
        let mut cells: Vec<(usize, usize)> = (0..n)
            .map(|i| {
                let (ix, iy) = cell_of(&grid, scale, pos[2 * i], pos[2 * i + 1]);
                (iy * w + ix, i)
            })
            .collect();
        cells.sort();
        let mut groups: Vec<(usize, Vec<usize>)> = Vec::new();
        for (c, i) in cells {
            match groups.last_mut() {
                Some((gc, v)) if *gc == c => v.push(i),
                _ => groups.push((c, vec![i])),
            }
        }
        assert_eq!(anchors.len, groups.len());
        // Anchor ids follow the first point of each cell.
        groups.sort_by_key(|(_, v)| v[0]);
        for (a, (c, members)) in groups.iter().enumerate() {
            assert_eq!(anchors.cell[a] as usize, *c);
            assert_eq!(anchors.count[a] as usize, members.len());
            let mx = members.iter().map(|&i| pos[2 * i] as f64).sum::<f64>() / members.len() as f64;
            let my = members.iter().map(|&i| pos[2 * i + 1] as f64).sum::<f64>() / members.len() as f64;
            assert!((anchors.centroid[2 * a] as f64 - mx).abs() < 1e-4);
            assert!((anchors.centroid[2 * a + 1] as f64 - my).abs() < 1e-4);
            for &i in members {
                assert_eq!(pa[i] as usize, a);
            }
        }
    }
}
