//! The `[site]` table of vehicle.toml: the site this truck works in, its map
//! (roadmap, stations, pallets) and the mission it runs at start. It is the
//! truck's data, not the simulator's: on a real vehicle there is no
//! simulator, and the deliberative layer, the fleet link and the recorder
//! still need the map. The simulator emulates this site, so its world is the
//! same map.
//!
//! The keys were `sim.map` and `sim.mission` before: given there (in the
//! file or in `FORKMESH_SET`) they are refused with the key they moved to,
//! not ignored, so an old file cannot run on a map it does not name.

use super::{ConfigError, Source};
use serde::Deserialize;
use std::path::PathBuf;

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SiteConfig {
    /// The site's map (config/maps/*.toml): the layers plan on it, the
    /// simulator builds its world from it.
    pub map: PathBuf,
    /// The mission the deliberative layer runs at start (config/missions/
    /// *.toml; empty: none, tasks come from `forkmesh task` or the fleet).
    /// In simulation the simulator plays its events too. A mission's own
    /// `map` wins over `map`.
    #[serde(default)]
    pub mission: PathBuf,
}

/// Keys of vehicle.toml that moved: (old, new).
pub const MOVED: [(&str, &str); 2] = [("sim.map", "site.map"), ("sim.mission", "site.mission")];

impl SiteConfig {
    pub fn validate(&self, src: &Source) -> Result<(), ConfigError> {
        if self.map.as_os_str().is_empty() {
            return Err(src.invalid("site.map", "must not be empty (the site's map file)"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::VehicleConfig;
    use std::path::Path;

    const FILE: &str = "config/vehicle.toml";

    fn shipped() -> String {
        std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../..")
                .join(FILE),
        )
        .unwrap()
    }

    fn load(text: &str, set: &[(&str, &str)]) -> Result<VehicleConfig, ConfigError> {
        let set: Vec<_> = set
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        VehicleConfig::from_source(&Source::from_text(Path::new(FILE), text), &set)
    }

    /// vehicle.toml as it was before `[site]`: the map and the mission under
    /// `[sim]`.
    fn old_file() -> String {
        let text = shipped();
        let start = text.find("[site]").unwrap();
        let end = start + text[start..].find("[sim]").unwrap();
        let mut old = format!("{}{}", &text[..start], &text[end..]);
        old = old.replacen(
            "[sim]\n",
            "[sim]\nmap = \"config/maps/warehouse.toml\"\nmission = \"\"\n",
            1,
        );
        old
    }

    #[test]
    fn the_site_map_and_mission_are_read() {
        let cfg = load(&shipped(), &[]).unwrap();
        assert_eq!(cfg.site.map, Path::new("config/maps/warehouse.toml"));
        assert_eq!(cfg.site.mission, Path::new(""));
        let cfg = load(
            &shipped(),
            &[
                ("site.map", "\"/tmp/x.toml\""),
                ("site.mission", "\"config/missions/paper.toml\""),
            ],
        )
        .unwrap();
        assert_eq!(cfg.site.map, Path::new("/tmp/x.toml"));
        assert_eq!(cfg.site.mission, Path::new("config/missions/paper.toml"));
    }

    #[test]
    fn an_empty_site_map_is_refused_with_its_key() {
        let e = load(&shipped(), &[("site.map", "\"\"")])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("key `site.map`: must not be empty")
                && e.ends_with("(the value comes from FORKMESH_SET)"),
            "{e}"
        );
    }

    /// Before: `sim.map` and `sim.mission` were where the deliberative
    /// layer, the fleet link and the recorder found the site. After: the
    /// keys are refused, in the file and in FORKMESH_SET, with the key they
    /// moved to; never silently dropped.
    #[test]
    fn an_old_sim_map_is_refused_naming_site_map() {
        let old = old_file();
        let line = old.lines().position(|l| l == "[sim]").unwrap() + 2;
        let e = load(&old, &[]).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "{FILE}:{line}: key `sim.map`: sim.map moved to site.map (write `map` under [site])"
            )
        );
        let only_mission = old.replacen("map = \"config/maps/warehouse.toml\"\n", "", 1);
        let e = load(&only_mission, &[]).unwrap_err().to_string();
        assert!(
            e.contains("key `sim.mission`: sim.mission moved to site.mission"),
            "{e}"
        );
        for (key, new) in MOVED {
            let e = load(&shipped(), &[(key, "\"m.toml\"")])
                .unwrap_err()
                .to_string();
            assert_eq!(
                e,
                format!(
                    "FORKMESH_SET: `{key}=\"m.toml\"`: {key} moved to {new} (set {new}=\"m.toml\")"
                )
            );
        }
    }
}
