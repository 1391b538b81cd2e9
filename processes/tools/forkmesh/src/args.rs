//! Value parsers for the command line: a number that cannot be used is
//! refused by clap with the argument's name and why, before anything starts
//! (`Duration::from_secs_f64(inf)` panicked).

/// Longest duration an argument may give: a week.
pub const MAX_SECONDS: f64 = 7.0 * 86_400.0;

/// A duration in seconds: a finite number in (0, a week].
pub fn seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number of seconds"))?;
    if v.is_finite() && v > 0.0 && v <= MAX_SECONDS {
        Ok(v)
    } else {
        Err(format!("{v} s: a duration must be in (0, {MAX_SECONDS}] s"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hole 9 (issue 11), `forkmesh task --wait-s inf`. Before: clap took
    /// any f64 and `Duration::from_secs_f64(inf)` panicked after the request
    /// was sent. After: refused by the value parser with the reason.
    #[test]
    fn non_finite_or_out_of_range_durations_are_refused() {
        assert_eq!(seconds("5"), Ok(5.0));
        assert_eq!(seconds(" 0.5 "), Ok(0.5));
        for bad in ["inf", "-inf", "nan", "NaN", "0", "-1", "1e300", "soon", ""] {
            assert!(seconds(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn clap_refuses_them_with_the_argument_name() {
        use clap::Parser;
        #[derive(Parser)]
        struct Cli {
            #[command(subcommand)]
            c: Sub,
        }
        #[derive(clap::Subcommand)]
        enum Sub {
            Task(crate::operator::TaskArgs),
            Watch(crate::watch::WatchArgs),
        }
        let e = Cli::try_parse_from(["fm", "task", "--cancel", "--wait-s", "inf"])
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("--wait-s") && e.contains("(0, 604800]"), "{e}");
        assert!(Cli::try_parse_from(["fm", "watch", "--for", "nan"]).is_err());
        assert!(Cli::try_parse_from(["fm", "task", "--cancel", "--wait-s", "2"]).is_ok());
    }
}
