//! The keys of a deployment config whose values name files, and the file's table with those
//! made absolute: what a tool needs to write a config into another folder (`evcatch setup`
//! writes the lab's config beside its models) that still means the same files as the one it
//! started from.

use crate::config::ConfigFile;
use std::path::{Path, PathBuf};

/// A key whose value is a file path, relative to the config's folder when not absolute.
#[derive(Debug, Clone, Copy)]
pub struct PathKey {
    /// Dotted table path; a last part `*` means every key of that table.
    pub key: &'static str,
    /// Values that are words, not paths (`"physics"`, `"sim"`).
    pub words: &'static [&'static str],
}

/// Every key any service resolves against the config's folder.
pub const PATH_KEYS: &[PathKey] = &[
    PathKey {
        key: "deployment.iceoryx2_config",
        words: &[],
    },
    PathKey {
        key: "deployment.iceoryx2_root",
        words: &[],
    },
    PathKey {
        key: "camera.replay.file",
        words: &[],
    },
    PathKey {
        key: "predictor.model",
        words: &["physics"],
    },
    PathKey {
        key: "predictor.per_sampling.*",
        words: &["physics"],
    },
    PathKey {
        key: "planner.calibration",
        words: &["sim"],
    },
    PathKey {
        key: "supervisor.exec.*",
        words: &[],
    },
];

impl ConfigFile {
    /// The table with every relative path of [`PATH_KEYS`] made absolute against this file's
    /// folder (itself made absolute against the working directory), so that the table, written
    /// anywhere, names the same files. Values of the wrong type are left for the section's
    /// own check to report.
    pub fn table_with_absolute_paths(&self) -> toml::Table {
        let mut table = self.table.clone();
        self.each_path(&mut table, |p, s| *s = p.to_string_lossy().into_owned());
        table
    }

    /// Every file or folder this config names (made absolute): what a tool reads through it,
    /// and so must never write over.
    pub fn named_paths(&self) -> Vec<PathBuf> {
        let mut paths = vec![];
        self.each_path(&mut self.table.clone(), |p, _| paths.push(p));
        paths
    }

    /// Calls `f` with the absolute path and the value of every [`PATH_KEYS`] entry of `table`.
    fn each_path(&self, table: &mut toml::Table, mut f: impl FnMut(PathBuf, &mut String)) {
        for k in PATH_KEYS {
            let (parent, last) = k.key.rsplit_once('.').expect("dotted key");
            let Some(t) = table_at(table, parent) else {
                continue;
            };
            let names: Vec<String> = if last == "*" {
                t.keys().cloned().collect()
            } else {
                vec![last.to_string()]
            };
            for name in names {
                if let Some(toml::Value::String(s)) = t.get_mut(&name)
                    && !k.words.contains(&s.as_str())
                {
                    let p = self.resolve(Path::new(s.as_str()));
                    f(std::path::absolute(&p).unwrap_or(p), s);
                }
            }
        }
    }
}

/// The table at dotted `path` in `table`, if every part is a table.
fn table_at<'a>(table: &'a mut toml::Table, path: &str) -> Option<&'a mut toml::Table> {
    let mut t = table;
    for part in path.split('.') {
        t = t.get_mut(part)?.as_table_mut()?;
    }
    Some(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relative_paths_become_absolute_and_words_stay() {
        let f = ConfigFile::parse(
            Path::new("/etc/evcatch/evcatch.toml"),
            "[deployment]\niceoryx2_config = \"iox.toml\"\n\
             [predictor]\nmodel = \"physics\"\n\
             [predictor.per_sampling]\nevents = \"../m/a.safetensors\"\nevents10hz = \"physics\"\n\
             [planner]\ncalibration = \"sim\"\n\
             [camera.replay]\nfile = \"/data/r.aedat4\"\n\
             [supervisor.exec]\ntracker = \"bin/t\"\n\
             [tracker]\nsampling = \"events\"\n",
        )
        .expect("parse");
        let t = f.table_with_absolute_paths();
        let at = |p: &str| {
            let mut v = &toml::Value::Table(t.clone());
            for part in p.split('.') {
                v = &v.as_table().expect("table")[part];
            }
            v.as_str().expect("string").to_string()
        };
        assert_eq!(at("deployment.iceoryx2_config"), "/etc/evcatch/iox.toml");
        assert_eq!(at("predictor.model"), "physics");
        assert_eq!(
            at("predictor.per_sampling.events"),
            "/etc/evcatch/../m/a.safetensors"
        );
        assert_eq!(at("predictor.per_sampling.events10hz"), "physics");
        assert_eq!(at("planner.calibration"), "sim");
        assert_eq!(at("camera.replay.file"), "/data/r.aedat4");
        assert_eq!(at("supervisor.exec.tracker"), "/etc/evcatch/bin/t");
        assert_eq!(at("tracker.sampling"), "events");
        // The files it names, for the tools that must not write over them: words are none.
        let named: Vec<String> = f
            .named_paths()
            .iter()
            .map(|p| p.to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            named,
            [
                "/etc/evcatch/iox.toml",
                "/data/r.aedat4",
                "/etc/evcatch/../m/a.safetensors",
                "/etc/evcatch/bin/t"
            ]
        );
    }

    #[test]
    fn a_relative_config_path_still_gives_absolute_paths() {
        let f = ConfigFile::parse(
            Path::new("deploy/evcatch.toml"),
            "[planner]\ncalibration = \"cal.toml\"\n",
        )
        .expect("parse");
        let t = f.table_with_absolute_paths();
        let cal = t["planner"]["calibration"].as_str().expect("string");
        assert!(Path::new(cal).is_absolute(), "{cal}");
        assert!(cal.ends_with("deploy/cal.toml"), "{cal}");
    }
}
