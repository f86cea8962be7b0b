# feat=idf: inverse-dynamics features. The CNN is trained only to predict a_t from (phi(x_t), phi(x_t+1)).
kind: idf
