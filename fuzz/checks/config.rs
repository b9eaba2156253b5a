//! Config files (`orchestrator run|simulate|check CONFIG`, docs/interface.md): whatever the
//! bytes, parsing returns, and a file that parses resolves, as the coverage mission and as the
//! formation mission, to settings or a named error, never a panic; a resolved config resolves
//! again from what it writes (`config.resolved.toml`).

use std::path::Path;

use orchestrator::config::{resolve, ConfigFile, Overrides};

pub fn check(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(file) = toml::from_str::<ConfigFile>(text) else { return };
    // A folder that does not exist: a map named by path is an error, not a read of this machine.
    let base = Path::new("/nonexistent-fuzz-base");
    if let Ok(resolved) = resolve(file.clone(), &Overrides::default(), base, "o") {
        assert!(resolve(resolved.to_config_file(), &Overrides::default(), base, "o").is_ok(), "a resolved config did not resolve again");
    }
    let formation = Overrides { mission: Some("formation".into()), ..Overrides::default() };
    if let Ok(resolved) = orchestrator::formation::config::resolve(file, &formation, base, "o") {
        assert!(
            orchestrator::formation::config::resolve(resolved.to_config_file(), &formation, base, "o").is_ok(),
            "a resolved formation did not resolve again"
        );
    }
}
