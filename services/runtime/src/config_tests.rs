//! Unit tests of the config loader: defaults, key-naming errors, path resolution.

use super::config::*;
use std::path::Path;

fn parse(text: &str) -> ConfigFile {
    ConfigFile::parse(Path::new("/etc/evcatch/evcatch.toml"), text).expect("valid TOML")
}

#[test]
fn absent_file_and_absent_sections_give_the_defaults() {
    let d: DeploymentConfig = ConfigFile::defaults()
        .section("deployment")
        .expect("defaults are valid");
    assert_eq!(d.instance, "evcatch");
    assert_eq!(d.wait, WaitMode::Waitset);
    let d: DeploymentConfig = parse("[tracker]\n")
        .section("deployment")
        .expect("defaults are valid");
    assert_eq!(d.heartbeat_ms, 100);
}

#[test]
fn unknown_keys_wrong_types_and_bad_values_name_section_and_key() {
    let e = parse("[deployment]\nheartbeat = 5\n")
        .section::<DeploymentConfig>("deployment")
        .expect_err("unknown");
    assert!(
        e.to_string()
            .contains("[deployment] unknown field `heartbeat`"),
        "{e}"
    );
    let e = parse("[deployment]\ntick_ms = true\n")
        .section::<DeploymentConfig>("deployment")
        .expect_err("type");
    assert!(
        e.to_string().contains("[deployment] tick_ms: invalid type"),
        "{e}"
    );
    let e = parse("[deployment]\ntick_ms = 0\n")
        .section::<DeploymentConfig>("deployment")
        .expect_err("range");
    assert!(
        e.to_string().contains("[deployment] tick_ms: 0 is outside"),
        "{e}"
    );
    let e = parse("[deployment]\ninstance = \"a/b\"\n")
        .section::<DeploymentConfig>("deployment")
        .expect_err("name");
    assert!(e.to_string().contains("[deployment] instance"), "{e}");
    let e = parse("deployment = 3\n")
        .section::<DeploymentConfig>("deployment")
        .expect_err("not a table");
    assert!(e.to_string().contains("must be a table"), "{e}");
    let e = parse("[nope]\n")
        .check_sections(&["deployment"])
        .expect_err("section");
    assert!(e.to_string().contains("unknown section [nope]"), "{e}");
}

#[test]
fn syntax_errors_give_line_and_column() {
    let e = ConfigFile::parse(Path::new("x.toml"), "[deployment]\n\ninstance = \n")
        .expect_err("syntax");
    assert!(
        e.to_string().starts_with("config x.toml: line 3, column"),
        "{e}"
    );
}

#[test]
fn relative_paths_resolve_against_the_config_folder() {
    let f = parse("");
    assert_eq!(
        f.resolve(Path::new("iceoryx2.toml")),
        Path::new("/etc/evcatch/iceoryx2.toml")
    );
    assert_eq!(f.resolve(Path::new("/abs/x")), Path::new("/abs/x"));
    assert_eq!(
        ConfigFile::defaults().resolve(Path::new("rel")),
        Path::new("rel")
    );
}
