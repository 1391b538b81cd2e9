//! `forkmesh iox2-config`: an iceoryx2 config file for the upstream `iox2`
//! tool whose prefix is this vehicle's domain (`fm_fm01_`), so that
//! `iox2 service list`, `iox2 service hz` and `iox2 service record` see the
//! mesh. `iox2` takes no config option and reads no environment variable for
//! it: like every iceoryx2 program without a config of its own, it reads the
//! first of `./config/iceoryx2.toml` (of the folder it runs in),
//! `~/.config/iceoryx2/iceoryx2.toml` (the home folder of its user in
//! /etc/passwd, not `$HOME`) and `/etc/iceoryx2/iceoryx2.toml`. Run from the
//! repository's root it finds config/iceoryx2.toml, whose prefix is `fm_`
//! without the vehicle id: it sees nothing of the mesh.

use anyhow::{Context, Result, bail};
use shared::ipc::Domain;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct Iox2Args {
    /// Write the config here: a `config/iceoryx2.toml` (iox2 then runs in the
    /// folder above `config/`), `~/.config/iceoryx2/iceoryx2.toml` or
    /// `/etc/iceoryx2/iceoryx2.toml`. Default:
    /// target/forkmesh/iox2/<domain>/config/iceoryx2.toml.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print the config on stdout instead of writing it.
    #[arg(long, conflicts_with = "out")]
    pub print: bool,
}

/// The config the mesh's own nodes use (config/iceoryx2.toml with the
/// domain's prefix), as TOML: every global setting of the file, not only
/// the prefix, must match for `iox2` to see the services.
pub fn render(domain: &Domain) -> Result<String> {
    let config = domain.config()?;
    let text = toml::to_string(&config).context("serialize the iceoryx2 config")?;
    Ok(format!(
        "# forkmesh iox2-config: the iceoryx2 config of domain {}, for `iox2`.\n\
         # Written from config/iceoryx2.toml with the domain's prefix.\n{text}",
        domain.prefix
    ))
}

/// Where `iox2` reads a config file from, for a file written at `out`.
#[derive(Debug, PartialEq, Eq)]
pub enum Lookup {
    /// `<folder>/config/iceoryx2.toml`: run `iox2` in `<folder>`.
    InFolder(PathBuf),
    /// The user's or the system's file: `iox2` run in any folder without a
    /// `config/iceoryx2.toml` of its own.
    Anywhere,
}

/// How `iox2` finds `out` (absolute), or why it never would.
pub fn lookup(out: &Path, home: Option<&Path>) -> Result<Lookup, String> {
    if out.file_name().is_none_or(|n| n != "iceoryx2.toml") {
        return Err("iox2 reads only files named iceoryx2.toml".into());
    }
    let dir = out.parent().unwrap_or(Path::new("/"));
    if dir == Path::new("/etc/iceoryx2") || home.is_some_and(|h| dir == h.join(".config/iceoryx2"))
    {
        return Ok(Lookup::Anywhere);
    }
    if dir.file_name().is_some_and(|n| n == "config") {
        return Ok(Lookup::InFolder(
            dir.parent().unwrap_or(Path::new("/")).to_path_buf(),
        ));
    }
    Err(format!(
        "iox2 reads ./config/iceoryx2.toml, ~/.config/iceoryx2/iceoryx2.toml and \
         /etc/iceoryx2/iceoryx2.toml only, not {}",
        out.display()
    ))
}

/// The commands to type, for a config found as `lookup` says; the record
/// goes to `record_to` (absolute: the command runs in another folder).
pub fn commands(lookup: &Lookup, domain: &Domain, record_to: &Path) -> String {
    let pose = shared::topics::POSE.name;
    let run = |cmd: &str| match lookup {
        Lookup::InFolder(dir) => format!("    (cd {} && {cmd})\n", dir.display()),
        Lookup::Anywhere => format!("    {cmd}\n"),
    };
    let mut out = format!(
        "iox2 sees domain {} with this config, run as the mesh's user (iceoryx2 \
         creates its files 0600):\n",
        domain.prefix
    );
    out += &run("iox2 service list");
    out += &run(&format!("iox2 service hz {pose}"));
    out += &run(&format!(
        "iox2 service record {pose} --output {} --timeout-in-sec 10",
        record_to.display()
    ));
    if let Lookup::Anywhere = lookup {
        out += "from any folder without a config/iceoryx2.toml of its own (iox2 reads \
                that one first: the repository's root has one, prefix fm_).\n";
    }
    out
}

pub fn run(args: &Iox2Args) -> Result<()> {
    let (_, domain) = crate::load()?;
    let text = render(&domain)?;
    if args.print {
        print!("{text}");
        return Ok(());
    }
    let out = args.out.clone().unwrap_or_else(|| {
        PathBuf::from("target/forkmesh/iox2")
            .join(&domain.prefix)
            .join("config/iceoryx2.toml")
    });
    let out = std::path::absolute(&out).with_context(|| format!("{}", out.display()))?;
    let home = std::env::var_os("HOME").map(PathBuf::from);
    let found = match lookup(&out, home.as_deref()) {
        Ok(l) => l,
        Err(why) => bail!("--out {}: {why}", out.display()),
    };
    if let Some(dir) = out.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    }
    std::fs::write(&out, &text).with_context(|| format!("write {}", out.display()))?;
    println!("wrote {} (prefix {})", out.display(), domain.prefix);
    let record_to = std::path::absolute("pose.iox2rec").unwrap_or("pose.iox2rec".into());
    print!("{}", commands(&found, &domain, &record_to));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_rendered_config_has_the_domains_prefix() {
        let d = Domain::new("fm_fm01_".into()).unwrap();
        let text = render(&d).unwrap();
        let v: toml::Value = toml::from_str(&text).unwrap();
        assert_eq!(v["global"]["prefix"].as_str(), Some("fm_fm01_"));
        // And iceoryx2 reads it back as the same config.
        let back: iceoryx2::config::Config = toml::from_str(&text).unwrap();
        assert_eq!(back, d.config().unwrap());
    }

    #[test]
    fn where_iox2_finds_a_file() {
        let home = Path::new("/home/op");
        assert_eq!(
            lookup(Path::new("/srv/x/config/iceoryx2.toml"), Some(home)),
            Ok(Lookup::InFolder("/srv/x".into()))
        );
        assert_eq!(
            lookup(Path::new("/etc/iceoryx2/iceoryx2.toml"), Some(home)),
            Ok(Lookup::Anywhere)
        );
        assert_eq!(
            lookup(
                Path::new("/home/op/.config/iceoryx2/iceoryx2.toml"),
                Some(home)
            ),
            Ok(Lookup::Anywhere)
        );
        assert!(lookup(Path::new("/srv/x/iceoryx2.toml"), Some(home)).is_err());
        assert!(lookup(Path::new("/srv/x/config/fm.toml"), Some(home)).is_err());
    }

    #[test]
    fn the_commands_run_where_the_file_is_found() {
        let d = Domain::new("fm_fm01_".into()).unwrap();
        let c = commands(
            &Lookup::InFolder("/srv/x".into()),
            &d,
            Path::new("/r/p.rec"),
        );
        assert!(c.contains("(cd /srv/x && iox2 service list)"), "{c}");
        assert!(c.contains("iox2 service hz forkmesh/resource/pose"), "{c}");
        assert!(c.contains("--output /r/p.rec"), "{c}");
        let c = commands(&Lookup::Anywhere, &d, Path::new("/r/p.rec"));
        assert!(c.contains("\n    iox2 service list\n"), "{c}");
    }
}
