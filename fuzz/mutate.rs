//! Mutators: raw bytes (flips, interesting values, insert/delete/duplicate, splice,
//! truncate) and JSON values (numbers at the edges, wrong types, missing keys, arrays of
//! the wrong length). Generated sizes are capped so one case stays well under 1 GiB.
use serde_json::Value;
use zlik::rng::SplitMix64;

pub const MAX_LEN: usize = 1 << 20;

pub struct Rng(pub SplitMix64);

impl Rng {
    pub fn below(&mut self, n: usize) -> usize {
        (self.0.next_u64() % n.max(1) as u64) as usize
    }
    pub fn chance(&mut self, one_in: usize) -> bool {
        self.below(one_in) == 0
    }
    pub fn pick<'a, T>(&mut self, xs: &'a [T]) -> &'a T {
        &xs[self.below(xs.len())]
    }
}

/// 1–4 byte-level edits of `b`; `other` is another corpus entry to splice from.
pub fn bytes(r: &mut Rng, b: &mut Vec<u8>, other: &[u8]) {
    for _ in 0..1 + r.below(4) {
        let n = b.len();
        match r.below(8) {
            0 if n > 0 => {
                let i = r.below(n);
                b[i] ^= 1 << r.below(8);
            }
            1 if n > 0 => {
                let i = r.below(n);
                b[i] = *r.pick(&[0, 1, 0x7f, 0x80, 0xff, b'"', b'{', b'9', b'-', b'.']);
            }
            2 => {
                let at = r.below(n + 1);
                let k = 1 + r.below(16);
                let ins: Vec<u8> = (0..k).map(|_| r.below(256) as u8).collect();
                b.splice(at..at, ins);
            }
            3 if n > 0 => {
                let at = r.below(n);
                let k = (1 + r.below(64)).min(n - at);
                b.drain(at..at + k);
            }
            4 if n > 0 => {
                let at = r.below(n);
                let k = (1 + r.below(256)).min(n - at);
                let dup = b[at..at + k].to_vec();
                let to = r.below(n + 1);
                b.splice(to..to, dup);
            }
            5 if !other.is_empty() => {
                let at = r.below(n + 1);
                let from = r.below(other.len());
                let k = (1 + r.below(512)).min(other.len() - from);
                b.truncate(at);
                b.extend_from_slice(&other[from..from + k]);
            }
            6 if n > 0 => b.truncate(r.below(n)),
            _ if n >= 4 => {
                // A little-endian length/offset field pushed to an edge value.
                let i = r.below(n - 3);
                let v = *r.pick(&[0u32, 1, 0x7fff_ffff, 0xffff_ffff, 0x8000_0000, n as u32 * 2]);
                b[i..i + 4].copy_from_slice(&v.to_le_bytes());
            }
            _ => b.push(r.below(256) as u8),
        }
    }
    b.truncate(MAX_LEN);
}

/// An edge number: zero, signs, huge, tiny, large integers.
pub fn number(r: &mut Rng) -> Value {
    let xs = [0.0, -0.0, 1.0, -1.0, 0.5, 1e308, -1e308, 1e-310, 3.4e38, 1e20, 9.007_199_254_740_993e15];
    match r.below(3) {
        0 => Value::from(*r.pick(&[0i64, -1, 1, 2, 7, 40, 10_000, i64::MAX, i64::MIN])),
        1 => Value::from(*r.pick(&[u64::MAX, 1 << 40])),
        _ => serde_json::Number::from_f64(*r.pick(&xs)).map_or(Value::Null, Value::Number),
    }
}

fn any_value(r: &mut Rng, depth: usize) -> Value {
    match r.below(if depth > 2 { 5 } else { 7 }) {
        0 => Value::Null,
        1 => Value::Bool(r.chance(2)),
        2 | 3 => number(r),
        4 => Value::String(r.pick(&["", "t0", "é", "none", "4WD", &"x".repeat(1000)]).to_string()),
        5 => Value::Array((0..r.below(9)).map(|_| any_value(r, depth + 1)).collect()),
        _ => Value::Object((0..r.below(4)).map(|i| (format!("k{i}"), any_value(r, depth + 1))).collect()),
    }
}

/// 1–3 edits at random places of a JSON value.
pub fn json(r: &mut Rng, v: &mut Value) {
    for _ in 0..1 + r.below(3) {
        edit(r, v, 0);
    }
}

fn edit(r: &mut Rng, v: &mut Value, depth: usize) {
    let descend = depth < 6 && r.below(3) != 0;
    match v {
        Value::Object(m) if descend && !m.is_empty() => {
            let k = m.keys().nth(r.below(m.len())).cloned().unwrap_or_default();
            match r.below(6) {
                0 => {
                    m.remove(&k);
                }
                1 => {
                    m.insert(format!("{k}_extra"), any_value(r, depth));
                }
                _ => edit(r, m.get_mut(&k).expect("key just listed"), depth + 1),
            }
        }
        Value::Array(a) if descend && !a.is_empty() => match r.below(6) {
            0 => {
                a.pop();
            }
            1 if a.len() < 4096 => {
                let dup = a[r.below(a.len())].clone();
                a.push(dup);
            }
            _ => {
                let i = r.below(a.len());
                edit(r, &mut a[i], depth + 1)
            }
        },
        _ => *v = if r.chance(2) { number(r) } else { any_value(r, depth) },
    }
}
