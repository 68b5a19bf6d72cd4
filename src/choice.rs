//! Enumerations a user picks by name (`--device cpu`, `Model.load(..., device="cpu")`, a
//! preset, a model kind): each lists its values with one line of help once, here in the
//! library, and every front end reads that list (the CLI builds its parsers and help from
//! it; the library's own `FromStr` errors name the same values).
pub trait Choice: Copy + PartialEq + Send + Sync + 'static {
    /// Every value, in the order help texts list them.
    const ALL: &'static [Self];
    /// The name a user types.
    fn name(self) -> &'static str;
    /// What the value means, one line.
    fn help(self) -> &'static str;
    /// Other names accepted on input.
    fn aliases(self) -> &'static [&'static str] {
        &[]
    }

    /// The value named `s` (a name or an alias), exactly as typed.
    fn from_name(s: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|v| v.name() == s || v.aliases().contains(&s))
    }

    /// "a, b or c": the names, for an error message.
    fn names() -> String {
        let n: Vec<&str> = Self::ALL.iter().map(|v| v.name()).collect();
        match n.split_last() {
            Some((last, rest)) if !rest.is_empty() => format!("{} or {last}", rest.join(", ")),
            _ => n.join(""),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Choice;

    #[derive(Clone, Copy, PartialEq, Debug)]
    enum Fruit {
        Apple,
        Pear,
        Plum,
    }
    impl Choice for Fruit {
        const ALL: &'static [Self] = &[Fruit::Apple, Fruit::Pear, Fruit::Plum];
        fn name(self) -> &'static str {
            match self {
                Fruit::Apple => "apple",
                Fruit::Pear => "pear",
                Fruit::Plum => "plum",
            }
        }
        fn help(self) -> &'static str {
            "a fruit"
        }
        fn aliases(self) -> &'static [&'static str] {
            if self == Fruit::Plum {
                &["prune"]
            } else {
                &[]
            }
        }
    }

    #[test]
    fn names_and_aliases_resolve_and_list() {
        assert_eq!(Fruit::from_name("pear"), Some(Fruit::Pear));
        assert_eq!(Fruit::from_name("prune"), Some(Fruit::Plum));
        assert_eq!(Fruit::from_name("Pear"), None);
        assert_eq!(Fruit::names(), "apple, pear or plum");
    }
}
