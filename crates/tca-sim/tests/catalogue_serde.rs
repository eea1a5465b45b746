//! The serde form of `Model` is the catalogue's: every name and alias
//! reads, only the name is written, so configurations recorded before the
//! catalogue still read.

use tca_sim::{CATALOGUE, Config, Model};

#[test]
fn names_and_aliases_read_and_only_names_are_written() {
    for info in &CATALOGUE {
        for name in std::iter::once(&info.name).chain(info.aliases) {
            let json = format!("\"{name}\"");
            assert_eq!(serde_json::from_str::<Model>(&json).unwrap(), info.model);
        }
        let written = serde_json::to_string(&info.model).unwrap();
        assert_eq!(written, format!("\"{}\"", info.name));
    }
    assert!(serde_json::from_str::<Model>("\"nope\"").is_err());
}

#[test]
fn a_configuration_keeps_its_serde_form() {
    let json = serde_json::to_string(&Config::normal_conditions()).unwrap();
    assert_eq!(
        json,
        "{\"model\":\"vdr\",\"cells\":300,\"vehicles\":40,\"vmax\":5,\
         \"p0\":{\"kind\":\"constant\",\"value\":0.5},\
         \"p\":{\"kind\":\"constant\",\"value\":0.01},\
         \"init\":\"random\",\"init_speed\":\"zero\",\"seed\":1,\
         \"extra\":{\"ps\":0.5,\"pac\":0.9,\"pdc\":0.9,\"h\":1.12,\"open\":null,\"light\":null}}"
    );
}
