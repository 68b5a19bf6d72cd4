//! Every number of every built-in config, run and drive, replaced in turn by NaN, ±∞
//! and a negative value: the config is refused with an error naming that key, except
//! the keys where a negative number means something (listed with their meaning). The
//! keys are read from the files, so a key added later is covered without a new test
//! (docs/reliability.md, "Configs").
use zlik::builtin::{DRIVE_CONFIGS, RUN_CONFIGS};

/// Keys a negative value is meant for.
const NEGATIVE_MEANS_SOMETHING: [(&str, &str); 3] = [
    ("v_min", "reversing (down to -1000 m/s)"),
    ("clip", "<= 0 turns clipping off"),
    ("announce_delay_s", "the monitor speaks before the damage strikes (down to -60 s)"),
];

/// Every numeric leaf of `v` as a path of keys (array elements by index).
fn numbers(v: &toml::Value, path: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    match v {
        toml::Value::Integer(_) | toml::Value::Float(_) => out.push(path.clone()),
        toml::Value::Table(t) => {
            for (k, v) in t {
                path.push(k.clone());
                numbers(v, path, out);
                path.pop();
            }
        }
        toml::Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                path.push(i.to_string());
                numbers(v, path, out);
                path.pop();
            }
        }
        _ => {}
    }
}

fn set(v: &mut toml::Value, path: &[String], x: toml::Value) {
    let slot = path.iter().fold(v, |v, k| match v {
        toml::Value::Array(a) => &mut a[k.parse::<usize>().unwrap()],
        _ => &mut v[k.as_str()],
    });
    *slot = x;
}

/// The key an error must name: the last non-index element of `path`.
fn key(path: &[String]) -> &str {
    path.iter().rev().find(|k| k.parse::<usize>().is_err()).map_or("", String::as_str)
}

/// Each config of `files` through `parse`, with each number replaced by each bad value.
fn every_number_is_checked(files: &[(&str, &str)], parse: &dyn Fn(&str) -> Result<(), String>) -> usize {
    let mut cases = 0;
    for (name, text) in files {
        let base: toml::Value = toml::from_str(text).unwrap();
        parse(text).unwrap_or_else(|e| panic!("the built-in {name} is refused: {e}"));
        let mut leaves = vec![];
        numbers(&base, &mut vec![], &mut leaves);
        assert!(!leaves.is_empty(), "{name}: no numbers found");
        for path in &leaves {
            let k = key(path);
            let negative_ok = NEGATIVE_MEANS_SOMETHING.iter().any(|(n, _)| *n == k);
            let integer = matches!(
                path.iter().fold(&base, |v, k| match v {
                    toml::Value::Array(a) => &a[k.parse::<usize>().unwrap()],
                    _ => &v[k.as_str()],
                }),
                toml::Value::Integer(_)
            );
            let negative = if integer { toml::Value::Integer(-1) } else { toml::Value::Float(-1.0) };
            let mut bad = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY].map(toml::Value::Float).to_vec();
            if !negative_ok {
                bad.push(negative);
            }
            for x in bad {
                let mut v = base.clone();
                set(&mut v, path, x.clone());
                let text = toml::to_string(&v).unwrap();
                cases += 1;
                match parse(&text) {
                    Ok(()) => panic!("{name}: {} = {x} was accepted", path.join(".")),
                    Err(e) => assert!(
                        e.contains(k),
                        "{name}: {} = {x}: the error does not name `{k}`: {e}",
                        path.join(".")
                    ),
                }
            }
        }
    }
    cases
}

#[test]
fn every_number_of_every_drive_config_is_checked() {
    let parse =
        |t: &str| zlik::plan::drive::DriveFile::parse(t, "test").map(|_| ()).map_err(|e| e.to_string());
    let n = every_number_is_checked(&DRIVE_CONFIGS, &parse);
    println!("drive configs: {n} bad values refused by name");
}

#[test]
fn every_number_of_every_run_config_is_checked() {
    let parse = |t: &str| zlik::models::config::parse(t, "test").map(|_| ()).map_err(|e| e.to_string());
    let n = every_number_is_checked(&RUN_CONFIGS, &parse);
    println!("run configs: {n} bad values refused by name");
}
