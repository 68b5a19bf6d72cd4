//! The command line as a user meets it: one flag name per concept across subcommands,
//! help on every flag, one device default. Walks clap's whole command tree, so a new
//! subcommand or flag is checked without touching this file.
use super::Cli;
use clap::{Arg, Command, CommandFactory, Parser};

/// Retired spellings (hidden aliases for one release) and the name that replaced them:
/// `--data` a dataset folder, `--run` a run folder, `--encoder` a sentence-encoder
/// folder, `--model` the model kind only.
const RETIRED: &[(&str, &str)] =
    &[("minilm", "encoder"), ("dataset", "data"), ("pretrain", "run"), ("from", "run")];

/// Every (subcommand path, argument) of the tree, clap's own --help/--version left out.
fn all_args() -> Vec<(String, Arg)> {
    fn walk(cmd: &Command, path: &str, out: &mut Vec<(String, Arg)>) {
        for a in cmd.get_arguments() {
            if !matches!(a.get_id().as_str(), "help" | "version") {
                out.push((path.to_string(), a.clone()));
            }
        }
        for sub in cmd.get_subcommands() {
            walk(sub, &format!("{path} {}", sub.get_name()), out);
        }
    }
    let mut out = Vec::new();
    walk(&Cli::command(), "zlik", &mut out);
    out
}

#[test]
fn clap_accepts_the_tree() {
    Cli::command().debug_assert();
}

#[test]
fn every_visible_flag_has_help() {
    let missing: Vec<String> = all_args()
        .iter()
        .filter(|(_, a)| !a.is_hide_set() && a.get_help().is_none() && a.get_long_help().is_none())
        .map(|(p, a)| format!("{p} {}", a.get_long().map_or(a.get_id().to_string(), |l| format!("--{l}"))))
        .collect();
    assert!(missing.is_empty(), "flags without help text: {missing:?}");
}

#[test]
fn one_name_per_concept() {
    let args = all_args();
    for (path, a) in &args {
        let Some(long) = a.get_long() else { continue };
        if let Some((_, new)) = RETIRED.iter().find(|(old, _)| *old == long) {
            panic!("{path} --{long}: the concept is --{new} (keep --{long} as a hidden alias)");
        }
        // An old spelling lives on only as a hidden alias of its replacement
        // (`--model` was also the encoder folder and the run folder).
        for alias in a.get_all_aliases().unwrap_or_default() {
            let allowed = RETIRED
                .iter()
                .chain(&[("model", "encoder"), ("model", "run")])
                .any(|&(o, n)| o == alias && n == long);
            assert!(allowed, "{path} --{long} has an alias --{alias} that is no retired name of it");
        }
        assert!(
            a.get_visible_aliases().unwrap_or_default().is_empty(),
            "{path} --{long}: old spellings stay hidden"
        );
        match long {
            // `--model` is the model kind only, offered as a list in --help.
            "model" => assert!(!a.get_possible_values().is_empty(), "{path} --model must be a model kind"),
            "device" => {
                let d: Vec<_> =
                    a.get_default_values().iter().map(|v| v.to_string_lossy().into_owned()).collect();
                assert_eq!(d, ["auto"], "{path} --device must default to auto");
            }
            "preset" => assert!(!a.get_possible_values().is_empty(), "{path} --preset must list its values"),
            _ => {}
        }
    }
}

#[test]
fn machine_readable_output_where_promised() {
    let args = all_args();
    for cmd in ["zlik doctor", "zlik model params", "zlik bench model", "zlik eval", "zlik bench kernels"] {
        assert!(args.iter().any(|(p, a)| p == cmd && a.get_long() == Some("json")), "{cmd} has no --json");
    }
}

#[test]
fn old_spellings_still_parse() {
    use super::Command as C;
    let cli =
        Cli::try_parse_from(["zlik", "predict", "--model", "r", "--input", "i.json", "--out", "o.json"])
            .expect("--model on predict is the old name of --run");
    assert!(matches!(cli.command, C::Predict { ref run, .. } if run.as_os_str() == "r"));
    let cli = Cli::try_parse_from(["zlik", "embed-damage", "--pretrain", "p", "--table", "t", "--out", "o"])
        .expect("--pretrain is the old name of --run");
    assert!(matches!(cli.command, C::EmbedDamage { ref run, .. } if run.as_os_str() == "p"));
    let cli = Cli::try_parse_from(["zlik", "data", "inspect", "datasets/quick"]).expect("positional DIR");
    assert!(matches!(cli.command, C::Data { what: super::data::DataWhat::Inspect { ref data, .. } }
        if data.path().as_os_str() == "datasets/quick"));
    let cli = Cli::try_parse_from(["zlik", "finetune", "--from", "runs/anycar", "--budget", "1m30s"])
        .expect("--from and a humantime budget");
    assert!(matches!(cli.command, C::Finetune { ref budget, .. } if budget.secs == 90.0));
    assert!(Cli::try_parse_from(["zlik", "train", "--model", "transformer"]).is_err(), "unknown model kind");
    assert!(Cli::try_parse_from(["zlik", "generate", "--preset", "huge", "--out", "x"]).is_err());
}

/// Every numeric flag refuses what no count or physical quantity can be: NaN, infinity,
/// a negative number, and 0 unless 0 means something (listed here with its meaning).
/// Walks the whole tree, so a numeric flag added later is covered.
#[test]
fn numeric_flags_refuse_nan_negative_and_meaningless_zero() {
    const ZERO_MEANS: &[(&str, &str)] = &[
        ("seed", "the first seed"),
        ("paraphrases", "no paraphrases"),
        ("warmup", "no untimed calls"),
        ("min-trial-s", "keep every stretch"),
    ];
    let mut seen = 0;
    let mut bad = vec![];
    for (path, a) in all_args().into_iter().filter(|(_, a)| a.get_action().takes_values()) {
        // The flag's own value parser, on its own (no requires or conflicts).
        let parser = a.get_value_parser().clone();
        let accepts = |v: &str| {
            let probe = Arg::new("x").long("x").value_parser(parser.clone());
            Command::new("probe").arg(probe).try_get_matches_from(["probe", "--x", v]).is_ok()
        };
        // Numeric: takes "1" but not a word (paths and names take both, choices neither).
        if !accepts("1") || accepts("word") {
            continue;
        }
        seen += 1;
        let name = a.get_long().unwrap_or(a.get_id().as_str()).to_string();
        for v in ["nan", "inf", "-1"] {
            if accepts(v) {
                bad.push(format!("{path} --{name} {v}"));
            }
        }
        if accepts("0") != ZERO_MEANS.iter().any(|(n, _)| *n == name) {
            bad.push(format!("{path} --{name} 0 (accepted: {})", accepts("0")));
        }
    }
    assert!(seen > 20, "the walk found the numeric flags: {seen}");
    assert!(bad.is_empty(), "flags that take a value no count or quantity can be:\n{}", bad.join("\n"));
}
