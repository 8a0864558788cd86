"""The gait search: ``racing`` races actuations over the campaign's own uncertainty
(successive halving) into the directional library and the study set."""
